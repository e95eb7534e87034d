"""The wheel is the product (issue #20): built from the checkout, installed into a fresh venv
(no system site packages, dependencies at the versions of constraints.txt), it runs from an
unrelated directory: the calibration, maps, vehicles, scenarios and DBC are package data
(ecu/calib/bundled.py, importlib.resources), not files found next to a checkout.

Slow (a build, an install and a lockstep scenario: about two minutes); pip may fetch the build
backend (setuptools >= 77) and the dependencies from the registry.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from hil_tests.harness import known_failures_only

REPO = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.slow


def _run(cmd: list, cwd: Path, timeout_s: float = 900.0) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    return subprocess.run(
        [str(c) for c in cmd], cwd=cwd, env=env, capture_output=True, text=True,
        timeout=timeout_s, check=False,
    )  # fmt: skip


def _ok(proc: subprocess.CompletedProcess) -> str:
    assert proc.returncode == 0, f"{proc.args}: exit {proc.returncode}\n{proc.stderr[-3000:]}"
    return proc.stdout


PACKAGES = ("ecu", "dbc", "plant_sim", "hil_tests")
BUILD_FILES = ("pyproject.toml", "README.md", "LICENSE")


def _source_copy(dst: Path) -> Path:
    """The packages and build files alone: a build in the checkout would reuse its build/
    folder, which keeps modules deleted since."""
    junk = shutil.ignore_patterns("__pycache__", "*.pyc")
    for pkg in PACKAGES:
        shutil.copytree(REPO / pkg, dst / pkg, ignore=junk)
    for name in BUILD_FILES:
        shutil.copy2(REPO / name, dst / name)
    return dst


def test_the_wheel_runs_a_lockstep_scenario_from_an_unrelated_directory(tmp_path):
    src = _source_copy(tmp_path / "src")
    dist = tmp_path / "dist"
    _ok(_run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w", dist, src], src))
    (wheel,) = dist.glob("cao_ecu-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    for data in (
        "ecu/calib/data/ecu/ecu.yaml",
        "ecu/calib/data/maps/t4_straight.yaml",
        "ecu/calib/data/vehicles/e_class_sedan.yaml",
        "hil_tests/scenarios/t4_overtake_straight.yaml",
        "hil_tests/reference/t4_overtake_straight.json",
        "dbc/adas_bus.dbc",
    ):
        assert data in names, data
    assert not any(n.startswith(("tests/", "tools/", "benchmarks/")) for n in names)

    venv = tmp_path / "venv"
    try:
        _check_venv(tmp_path, venv, wheel)
    finally:  # ~400 MB: not left for pytest's kept temporary folders
        shutil.rmtree(venv, ignore_errors=True)
        shutil.rmtree(dist, ignore_errors=True)
        shutil.rmtree(src, ignore_errors=True)


def _check_venv(tmp_path: Path, venv: Path, wheel: Path) -> None:
    _ok(_run([sys.executable, "-m", "venv", venv], tmp_path))  # no system site packages
    bin_dir = venv / "bin"
    pip = [bin_dir / "python", "-m", "pip", "install", "-q", "-c", REPO / "constraints.txt"]
    _ok(_run([*pip, wheel], tmp_path))

    elsewhere = tmp_path / "elsewhere"  # no checkout, no package folder of the same name
    elsewhere.mkdir()
    for tool in ("ecu", "plant-sim", "canlog"):
        assert "usage:" in _ok(_run([bin_dir / tool, "--help"], elsewhere))
    # a subcommand of another package through the entry-point group canlog.commands
    assert "kpi" in _ok(_run([bin_dir / "canlog", "--help"], elsewhere))
    assert "t4_overtake_straight" in _ok(_run([bin_dir / "hil", "list"], elsewhere)).split()

    out = elsewhere / "out"
    proc = _run(
        [bin_dir / "hil", "run", "t4_overtake_straight", "--lockstep", "--out", out,
         "--no-figures", "--quiet"],
        elsewhere,
    )  # fmt: skip
    assert proc.returncode in (0, 1), f"exit {proc.returncode}\n{proc.stderr[-3000:]}"
    assert (out / "candump.log").stat().st_size > 10_000
    report = json.loads((out / "report.json").read_text())
    known_failures_only(proc.returncode, report)
    installed = _ok(_run([bin_dir / "python", "-c", "import ecu; print(ecu.__file__)"], elsewhere))
    assert str(venv) in installed and str(REPO) not in installed
