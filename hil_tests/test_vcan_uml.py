"""The real-SocketCAN tier: T4 over ``socketcan:vcan0`` inside a user-mode Linux kernel.

``ecu`` and ``plant-sim`` run on the kernel's vcan0 (the same code as on a Linux host), can-utils
``candump -L vcan0`` records the log, and the log is judged by the same KPI code as every other
run, inside UML by ``hil run`` and again here on the host from the file candump wrote. The run
is lockstep, so candump must have recorded exactly the frames of the same run on the embedded
bus: per message, the same payloads in the same order (a frame lost or duplicated by the
kernel, the logger or the bus is found here).
Skipped, with the runner's reason, where user-mode-linux or ptrace is unavailable.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

import pytest

from hil_tests.harness import known_failures_only
from hil_tests.runner import judge_log

REPO = Path(__file__).resolve().parents[1]
UML_RUN = REPO / "tools" / "uml" / "uml-run"
BIN = Path(sys.executable).parent

pytestmark = [pytest.mark.uml, pytest.mark.slow]


def payloads_by_id(log: Path) -> dict[str, list[str]]:
    """Per arbitration id, the payloads of a candump -L log in log order (timestamps and the
    interface name aside: they differ between the two buses by design)."""
    out: dict[str, list[str]] = defaultdict(list)
    for line in log.read_text().splitlines():
        fields = line.split()
        if len(fields) == 3 and "#" in fields[2]:
            can_id, data = fields[2].split("#", 1)
            out[can_id.upper()].append(data.upper())
    return dict(out)


@pytest.fixture(scope="module")
def uml_available():
    res = subprocess.run([str(UML_RUN), "--check"], capture_output=True, text=True, timeout=120)
    if res.returncode == 77:
        pytest.skip(f"user-mode Linux unavailable here: {(res.stderr or res.stdout).strip()}")
    assert res.returncode == 0, res.stderr


def test_t4_over_socketcan_vcan0_recorded_by_candump(uml_available):
    # the output must live outside /tmp: UML mounts a private tmpfs there
    out = REPO / "out" / "pytest-uml-t4"
    out.mkdir(parents=True, exist_ok=True)
    for f in out.iterdir():
        if f.is_file():
            f.unlink()
    cmd = [
        str(UML_RUN), "--timeout", "1200", "--workdir", str(REPO), "--",
        str(BIN / "hil"), "run", "t4_overtake_straight", "--bus", "socketcan:vcan0",
        "--logger", "candump", "--out", str(out), "--no-figures", "--quiet",
    ]  # fmt: skip
    # no host key file inside UML (the test session's CAO_SECOC_KEY_FILE lies under the host's
    # /tmp): hil run writes the run's own key into its output folder, in the repository
    env = {k: v for k, v in os.environ.items() if k != "CAO_SECOC_KEY_FILE"}
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=1500, cwd=REPO, env=env)
    assert (out / "report.json").exists(), (res.stdout + res.stderr)[-3000:]
    report = json.loads((out / "report.json").read_text())
    # T4's verdict as on the embedded bus: passes, or fails only its declared known failures
    assert "Traceback" not in res.stdout + res.stderr, res.stderr[-3000:]
    known_failures_only(res.returncode, report)
    log = out / "candump.log"
    lines = log.read_text().splitlines()
    assert len(lines) > 10_000
    assert all(" vcan0 " in line for line in lines[:100])  # written by can-utils on vcan0
    # decodes with canlog on the host
    dec = subprocess.run(
        [str(BIN / "canlog"), "decode", str(log), "--id", "ADAS_Status"],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert dec.returncode == 0, dec.stderr[-2000:]
    assert "ControllerState=ACTIVE" in dec.stdout
    # and passes the same checks when judged again here, from the file candump wrote
    again = judge_log(log, "t4_overtake_straight", realtime=False)
    assert not again["unexpected_failures"], again["unexpected_failures"]
    failed = {c["name"] for c in report["checks"] if not c["passed"]}
    assert {c["name"] for c in again["checks"] if not c["passed"]} == failed
    assert again["tactical_sequence"] == report["tactical_sequence"]
    # every frame: the same lockstep run on the embedded bus, recorded by canlog
    embedded = REPO / "out" / "pytest-uml-t4-embedded"
    ref = subprocess.run(
        [str(BIN / "hil"), "run", "t4_overtake_straight", "--lockstep", "--out", str(embedded),
         "--no-figures", "--quiet"], capture_output=True, text=True, timeout=900, cwd=REPO,
        env={**os.environ, "CAO_SECOC_KEY_FILE": str(out / "secoc.key")},  # the same MACs
    )  # fmt: skip
    assert "Traceback" not in ref.stdout + ref.stderr, ref.stderr[-3000:]
    want, got = payloads_by_id(embedded / "candump.log"), payloads_by_id(log)
    counts = {k: (len(want.get(k, [])), len(got.get(k, []))) for k in sorted({*want, *got})}
    assert {k: c for k, c in counts.items() if c[0] != c[1]} == {}, "frame counts differ"
    differ = [k for k in want if want[k] != got[k]]
    assert differ == [], f"payload sequences differ for ids {differ}"
    assert sum(c[0] for c in counts.values()) == len(lines)
