"""The bench clock: every frame of a lockstep log at its own simulated send time."""

from __future__ import annotations

from dbc.benchclock import LOCKSTEP_EPOCH_S
from dbc.bus.logger import format_candump_line
from dbc.codec import FramePacker
from hil_tests.kpi import read_run_log


def _plant_order_log(database, path, n_steps: int, *, with_clock: bool = True) -> None:
    """What the bench puts on the bus: per 20 ms step the clock, the frames due at t_k, the
    sync, the ECU's status, and half-way the 10 ms batch."""
    packer = FramePacker(database)
    frames = []
    for k in range(n_steps):
        t = 0.02 * k
        if with_clock:
            frames.append(packer.encode("SIM_Clock", {"SimTime": t}))
        frames.append(packer.encode("SIM_TruthAccel", {"TruthStation": 100.0 + k}))
        frames.append(packer.encode("SIM_TruthMotion", {"TruthVx": 20.0}))
        frames.append(packer.encode("SIM_Sync", {"Mode": 1, "Step": k}))
        frames.append(packer.encode("ADAS_Status", {"StepEcho": k % 256, "TacticalState": k % 2}))
        if with_clock:
            frames.append(packer.encode("SIM_Clock", {"SimTime": t + 0.01}))
        frames.append(packer.encode("EPS_Status", {}))
    # a candump of the wall clock (as can-utils writes it): the judge must not depend on it
    lines = [format_candump_line(1e9 + 0.5 * i, "vcan0", f) for i, f in enumerate(frames)]
    path.write_text("\n".join(lines) + "\n")


def test_truth_frames_stand_at_the_time_of_their_own_step(database, tmp_path):
    log = tmp_path / "candump.log"
    _plant_order_log(database, log, 50)
    run = read_run_log(log, database)
    acc = run.get("SIM_TruthAccel")
    step = (acc["TruthStation"] - 100.0).round()
    assert abs(acc.t - 0.02 * step).max() < 1e-5  # truth of step k at t_k, not t_{k-1}
    status = run.get("ADAS_Status")
    # the ECU's answer to the sync of step k stands at t_k
    ks = (status.t / 0.02).round()
    assert abs(status.t - 0.02 * ks).max() < 1e-5 and (status["TacticalState"] == ks % 2).all()
    mot = run.get("SIM_TruthMotion")
    assert abs((mot.t[-1] - mot.t[0]) - 0.98) < 1e-5  # 50 steps: 0.98 s from first to last


def test_an_older_log_without_the_clock_keeps_the_sync_time_base(database, tmp_path):
    log = tmp_path / "candump.log"
    _plant_order_log(database, log, 10, with_clock=False)
    acc = read_run_log(log, database).get("SIM_TruthAccel")
    step = (acc["TruthStation"] - 100.0).round()
    # the old bench's placement: the start-of-step batch one sync (20 ms) early
    assert abs(acc.t[1:] - 0.02 * (step[1:] - 1)).max() < 1e-5


def test_epoch_is_whole_seconds_in_the_past():
    assert isinstance(LOCKSTEP_EPOCH_S, int) and 1.7e9 < LOCKSTEP_EPOCH_S < 1.8e9
