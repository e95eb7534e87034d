"""Hostile input at the command line (issue #23 item 5, docs/hostile_input.md): every row of
the issue's list gives one line on stderr and its exit status, never a traceback or a hang;
and the bench notices a dead ECU at once.

The rows run the console scripts' ``main`` in this process (each fails before it would start
anything), and a few as real processes, to show the scripts behave the same.
"""

from __future__ import annotations

import gzip
import json
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.conftest import REPO, run, script

T4_MAP = REPO / "ecu/calib/data/maps/t4_straight.yaml"
T4 = "t4_overtake_straight"
T4_FILE = REPO / "hil_tests/scenarios/t4_overtake_straight.yaml"
VEHICLE = REPO / "ecu/calib/data/vehicles/e_class_sedan.yaml"
REFERENCE_LOG = REPO / "hil_tests/reference/t4_overtake_straight.log.gz"


def _scenario(tmp: Path, name: str, *, host: str, extra: str = "", map_path: Path = T4_MAP):
    path = tmp / f"{name}.yaml"
    path.write_text(
        f"name: {name}\nmap: {map_path}\nvehicle: {VEHICLE}\nduration_s: 5\nhost: {host}\n{extra}"
    )
    return path


@pytest.fixture(scope="module")
def inputs(tmp_path_factory) -> dict[str, Path]:
    """The hostile files: scenarios that do not fit their map, a map with a zero-length
    segment, logs that cannot be replayed."""
    tmp = tmp_path_factory.mktemp("hostile")
    zero = tmp / "zero_segment.yaml"
    zero.write_text(
        "name: zero_segment\nlanes: {count: 2, width_m: 3.75}\nspeed_limit_mps: 25\n"
        "friction: 0.9\nsegments:\n  - {type: straight, length_m: 100}\n"
        "  - {type: straight, length_m: 0}\n"
    )
    raw = REFERENCE_LOG.read_bytes()
    files = {
        "lane7": _scenario(tmp, "lane7", host="{station_m: 10, lane: 7, speed_mps: 20}"),
        "off_map": _scenario(tmp, "off_map", host="{station_m: 5000, lane: 0, speed_mps: 20}"),
        "negative_speed": _scenario(
            tmp, "negative_speed", host="{station_m: 10, lane: 0, speed_mps: 20}",
            extra="ecu: {desired_speed_mps: -5}\n",
        ),
        "zero_segment": _scenario(
            tmp, "zero_segment_run", host="{station_m: 10, lane: 0, speed_mps: 20}",
            map_path=zero,
        ),
        "zero_map": zero,
        "empty_log": tmp / "empty.log",
        "garbage_log": tmp / "garbage.log",
        "truncated_log": tmp / "truncated.log.gz",
        "ecu_only_log": tmp / "ecu_only.log",
    }  # fmt: skip
    files["empty_log"].write_text("")
    files["garbage_log"].write_text("this is not a candump log\n\x00\x01garbage\n")
    files["truncated_log"].write_bytes(raw[: len(raw) // 3])
    ecu_lines = [ln for ln in gzip.decompress(raw).decode().splitlines() if " 0A0#" in ln]
    files["ecu_only_log"].write_text("\n".join(ecu_lines[:50]) + "\n")
    return files


def _main(name: str):
    if name == "ecu":
        from ecu.cli import main
    elif name == "plant-sim":
        from plant_sim.cli import main
    else:
        from hil_tests.cli import main
    return main


ECU = ["--map", str(T4_MAP)]
# (id, script, arguments ({NAME} = a file of the ``inputs`` fixture), exit status, a piece of
# the one line on stderr). docs/hostile_input.md shows the same rows with their messages.
ROWS = [
    ("hil-bus-unknown", "hil", ["run", T4, "--bus", "foo"], 2, "unknown bus interface 'foo'"),
    ("hil-bus-empty", "hil", ["run", T4, "--bus", ""], 2, "empty bus spec"),
    ("hil-bus-no-channel", "hil", ["run", T4, "--bus", "socketcan"], 2, "needs a channel"),
    ("hil-bus-bad-option", "hil", ["run", T4, "--bus", "udp_multicast,port"], 2, "bad option"),
    ("hil-bus-not-multicast", "hil", ["run", T4, "--bus", "udp_multicast:1.2.3.4"], 2,
     "multicast group address"),
    ("hil-bus-port", "hil", ["run", T4, "--bus", "udp_multicast,port=99999"], 2,
     "port must be 1 to 65535"),
    ("hil-bus-virtual", "hil", ["run", T4, "--bus", "virtual:x"], 2, "in-process bus"),
    ("hil-timeout-nan", "hil", ["run", T4, "--timeout", "nan"], 2, "--timeout must be"),
    ("hil-timeout-negative", "hil", ["run", T4, "--timeout", "-1"], 2, "--timeout must be"),
    ("hil-timeout-inf", "hil", ["run", T4, "--timeout", "inf"], 2, "--timeout must be"),
    ("hil-lane-not-on-map", "hil", ["run", "{lane7}"], 2, "host.lane: lane 7 is not on the map"),
    ("hil-host-off-map", "hil", ["run", "{off_map}"], 2, "host.station_m: station 5000 m is off"),
    ("hil-negative-desired-speed", "hil", ["run", "{negative_speed}"], 2,
     "ecu.desired_speed_mps: must be > 0, got -5"),
    ("hil-zero-length-segment", "hil", ["run", "{zero_segment}"], 2,
     "segments[1].length_m: must be > 0, got 0"),
    ("hil-no-scenario", "hil", ["run", "no_such_scenario"], 2, "no scenario 'no_such_scenario'"),
    ("hil-demo-duration", "hil", ["demo", "--duration", "nan"], 2, "--duration must be"),
    ("ecu-bus-not-multicast", "ecu", [*ECU, "--bus", "udp_multicast:1.2.3.4"], 2,
     "multicast group address"),
    ("ecu-bus-port", "ecu", [*ECU, "--bus", "udp_multicast,port=0"], 2, "port must be"),
    ("ecu-bus-option", "ecu", [*ECU, "--bus", "udp_multicast,ttl=3"], 2, "unknown udp_multicast"),
    ("ecu-replay-empty", "ecu", [*ECU, "--replay", "{empty_log}"], 2, "no frames"),
    ("ecu-replay-garbage", "ecu", [*ECU, "--replay", "{garbage_log}"], 2, "not replayed"),
    ("ecu-replay-truncated", "ecu", [*ECU, "--replay", "{truncated_log}"], 2,
     "compressed log damaged"),
    ("ecu-replay-own-frames-only", "ecu", [*ECU, "--replay", "{ecu_only_log}"], 2,
     "no vehicle frames"),
    ("ecu-replay-missing", "ecu", [*ECU, "--replay", "/no/such.log"], 2, "cannot open"),
    ("ecu-max-speed-negative", "ecu", [*ECU, "--max-speed", "-5"], 2, "--max-speed must be"),
    ("ecu-max-speed-huge", "ecu", [*ECU, "--max-speed", "1e300"], 2, "--max-speed must be"),
    ("ecu-max-speed-nan", "ecu", [*ECU, "--max-speed", "nan"], 2, "--max-speed must be"),
    ("ecu-max-speed-inf", "ecu", [*ECU, "--max-speed", "inf"], 2, "--max-speed must be"),
    ("ecu-max-lat-accel-negative", "ecu", [*ECU, "--max-lat-accel", "-1"], 2,
     "--max-lat-accel must be"),
    ("ecu-max-lat-accel-inf", "ecu", [*ECU, "--max-lat-accel", "inf"], 2,
     "--max-lat-accel must be"),
    ("ecu-max-lat-jerk-zero", "ecu", [*ECU, "--max-lat-jerk", "0"], 2, "--max-lat-jerk must be"),
    ("ecu-duration-nan", "ecu", [*ECU, "--duration", "nan"], 2, "--duration must be"),
    ("ecu-zero-length-segment", "ecu", ["--map", "{zero_map}", "--bus", "virtual:x"], 2,
     "segments[1].length_m: must be > 0"),
    ("plant-bus-port", "plant-sim", ["--scenario", str(T4_FILE), "--bus",
                                     "udp_multicast,port=99999"], 2, "port must be 1 to 65535"),
    ("plant-lane-not-on-map", "plant-sim", ["--scenario", "{lane7}", "--bus", "virtual:x"], 2,
     "host.lane: lane 7 is not on the map"),
    ("plant-host-off-map", "plant-sim", ["--scenario", "{off_map}", "--bus", "virtual:x"], 2,
     "host.station_m: station 5000 m is off the map"),
    ("plant-duration-nan", "plant-sim", ["--scenario", str(T4_FILE), "--duration", "nan"], 2,
     "--duration must be"),
    ("plant-status-timeout", "plant-sim", ["--scenario", str(T4_FILE), "--status-timeout",
                                           "-1"], 2, "--status-timeout must be"),
    ("plant-start-timeout", "plant-sim", ["--scenario", str(T4_FILE), "--start-timeout",
                                          "inf"], 2, "--start-timeout must be"),
]  # fmt: skip


@pytest.mark.parametrize("name", ["ecu", "plant-sim"])
def test_no_secoc_key_gives_one_line_and_exit_2(name, monkeypatch, capsys):
    """ecu and plant-sim never run unauthenticated (docs/secoc.md)."""
    from dbc.secoc import KEY_ENV

    monkeypatch.delenv(KEY_ENV, raising=False)
    args = [*ECU, "--bus", "virtual"] if name == "ecu" else ["--scenario", str(T4_FILE),
                                                             "--bus", "virtual"]  # fmt: skip
    assert _main(name)(args) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0] == (
        f"{name}: no SecOC key: give --secoc-key FILE or set {KEY_ENV} (docs/secoc.md)"
    ), lines


def _argv(args: list[str], inputs: dict[str, Path]) -> list[str]:
    return [a.format(**{k: str(v) for k, v in inputs.items()}) for a in args]


@pytest.mark.parametrize(("row", "name", "args", "code", "message"), ROWS, ids=[r[0] for r in ROWS])
def test_each_hostile_row_gives_one_line_and_its_exit_status(
    row, name, args, code, message, inputs, capsys
):
    assert _main(name)(_argv(args, inputs)) == code
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith(f"{name}: ") and message in lines[0], lines[0]
    assert "Traceback" not in err


SUBPROCESS_ROWS = ["hil-bus-unknown", "ecu-bus-not-multicast", "plant-lane-not-on-map",
                   "ecu-max-speed-nan"]  # fmt: skip


@pytest.mark.parametrize("row", SUBPROCESS_ROWS)
def test_the_console_scripts_give_the_same_one_line(row, inputs):
    _, name, args, code, message = next(r for r in ROWS if r[0] == row)
    res = run([script(name), *_argv(args, inputs)], timeout=60)
    assert res.returncode == code, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], res.stderr


def test_the_doc_lists_every_row():
    doc = (REPO / "docs/hostile_input.md").read_text()
    missing = [r[0] for r in ROWS if f"`{r[0]}`" not in doc]
    assert not missing, f"docs/hostile_input.md lacks the rows {missing}"


# ------------------------------------------------------------------------------ the bench
class _Proc:
    def __init__(self, code: int | None) -> None:
        self.returncode = code

    def poll(self) -> int | None:
        return self.returncode


def test_the_runner_notices_a_dead_ecu_or_logger(tmp_path):
    from hil_tests.runner import _check_alive

    (tmp_path / "ecu.out").write_text('{"event": "start"}\necu: something went wrong\n')
    alive = {"ecu": _Proc(None), "logger": _Proc(None), "plant": _Proc(None)}
    _check_alive(alive, None, tmp_path, 3.0)
    with pytest.raises(RuntimeError, match=r"the ECU exited with status 1 at simulated time "
                                           r"3\.00 s: ecu: something went wrong"):  # fmt: skip
        _check_alive({**alive, "ecu": _Proc(1)}, None, tmp_path, 3.0)
    with pytest.raises(RuntimeError, match="the logger exited with status -9"):
        _check_alive({**alive, "logger": _Proc(-9)}, None, tmp_path, 3.0)


def test_an_ecu_the_scenario_killed_is_no_death(tmp_path):
    from hil_tests.runner import _check_alive

    class Faults:
        def __init__(self, killed):
            self.killed = killed
            self.restarts = 0

    dead = _Proc(-9)
    _check_alive({"ecu": dead, "logger": _Proc(None)}, Faults([dead]), tmp_path, 5.0)


def test_a_bench_that_never_started_reports_why_without_a_traceback(tmp_path):
    """The logger cannot start (candump on a bus that is not SocketCAN): no log, no
    judgement; the report says why, nothing raises (the issue's FileNotFoundError)."""
    from hil_tests.runner import run_scenario

    res = run_scenario(T4, tmp_path, mode="lockstep", logger="candump", figures=False, quiet=True)
    assert not res.passed and res.report["judged"] is False
    assert "needs a socketcan bus" in res.report["failure"]
    assert json.loads((tmp_path / "report.json").read_text())["judged"] is False


@pytest.mark.parametrize("bad", [float("nan"), -1.0, float("inf"), 0.0])
def test_run_scenario_rejects_a_limit_that_is_no_limit(bad, tmp_path):
    from hil_tests.runner import run_scenario

    with pytest.raises(ValueError, match="--timeout must be"):
        run_scenario(T4, tmp_path, timeout_s=bad)


RUN_WITH_DYING_ECU = """
import json, sys, time
from pathlib import Path
from hil_tests.runner import run_scenario
t0 = time.monotonic()
res = run_scenario(sys.argv[1], Path(sys.argv[2]), mode="lockstep", quiet=True, figures=False,
                   ecu_args=["--duration", "0.4"])
print(json.dumps({"failure": res.report["failure"], "passed": res.passed,
                  "wall_s": time.monotonic() - t0, "ecu": res.exit_codes.get("ecu")}))
"""


def test_the_bench_notices_at_once_that_the_ecu_died(tmp_path):
    """One lockstep run on the embedded bus whose ECU ends after 0.4 s of ECU time (it exits
    as a crashed ECU would, while the plant still runs): the runner ends the run at once
    with the cause, instead of the plant waiting 2 s per step until the run's limit."""
    t0 = time.monotonic()
    res = subprocess.run(
        [script("canbus"), "run", "--", sys.executable, "-c", RUN_WITH_DYING_ECU,
         str(T4_FILE), str(tmp_path / "run")],
        capture_output=True, text=True, timeout=240, cwd=REPO,
    )  # fmt: skip
    assert res.returncode == 0, res.stdout + res.stderr
    out = json.loads(res.stdout.strip().splitlines()[-1])
    assert not out["passed"]
    assert out["failure"].startswith("the ECU exited with status 0 at simulated time")
    assert out["wall_s"] < 60, out  # not the 600 s limit
    assert time.monotonic() - t0 < 120
