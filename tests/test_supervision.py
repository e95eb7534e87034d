"""Supervision: message validity (timeouts, errors, recovery) and the controller state machine."""

from __future__ import annotations

from dataclasses import replace

import pytest

from ecu.calib.bundled import load_default_ecu_config
from ecu.safety.supervision import (
    ControllerState,
    EventType,
    FaultCode,
    Supervisor,
)

SUP = load_default_ecu_config().supervision
CYCLES = {"LOC_Pose": 0.02, "IMU_Data": 0.01, "RADAR_Header": 0.05, "EPS_Status": 0.01}
REACTIONS = {
    "LOC_Pose": "soft_disable",
    "IMU_Data": "soft_disable",
    "RADAR_Header": "degrade",
    "EPS_Status": "immediate_disable",
}


def make(**kw) -> Supervisor:
    p = replace(SUP, messages=REACTIONS, engage_after_valid_s=0.1, **kw)
    return Supervisor(p, CYCLES)


def feed(sup: Supervisor, t0: float, t1: float, skip: set[str] = frozenset()) -> float:
    """Deliver every message at its cycle time from t0 to t1, updating every 10 ms."""
    t = t0
    k = round(t0 / 0.01)
    while t < t1 - 1e-9:
        for name, cyc in CYCLES.items():
            if name not in skip and k % round(cyc / 0.01) == 0:
                sup.frame_ok(name, t)
        if k % 2 == 0:
            sup.update(t, standstill=False)
        k += 1
        t = k * 0.01
    return t


def test_engages_after_all_inputs_valid():
    sup = make()
    assert sup.update(0.0, False).state == ControllerState.OFF
    t = feed(sup, 0.0, 0.3)
    assert sup.state == ControllerState.OFF  # radar needs 10 frames = 0.5 s
    feed(sup, t, 0.8)
    assert sup.state == ControllerState.ACTIVE
    assert sup.fault == FaultCode.NONE


def test_no_entry_while_an_input_is_missing():
    sup = make()
    feed(sup, 0.0, 1.0, skip={"LOC_Pose"})
    st = sup.update(1.0, False)
    assert st.state == ControllerState.OFF and st.event == EventType.NO_ENTRY
    assert "LOC_Pose" in st.invalid


@pytest.mark.parametrize(
    ("silenced", "state", "fault"),
    [
        ("RADAR_Header", ControllerState.DEGRADED, FaultCode.RADAR_LOST),
        ("LOC_Pose", ControllerState.SAFE_STOP, FaultCode.LOC_LOST),
        ("IMU_Data", ControllerState.SAFE_STOP, FaultCode.INPUT_TIMEOUT),
        ("EPS_Status", ControllerState.FAULT, FaultCode.INPUT_TIMEOUT),
    ],
)
def test_timeout_reaction(silenced, state, fault):
    sup = make()
    t = feed(sup, 0.0, 1.0)
    assert sup.state == ControllerState.ACTIVE
    timeout = 5 * CYCLES[silenced]
    last = sup.monitors[silenced].last_good_s
    t = feed(sup, t, last + timeout, skip={silenced})
    assert sup.state == ControllerState.ACTIVE, "reacted before the timeout"
    t = feed(sup, t, last + timeout + 0.025, skip={silenced})
    assert sup.state == state and sup.fault == fault
    assert sup.monitors[silenced].timeouts == 1


def test_errors_invalidate_and_a_run_of_good_frames_recovers():
    sup = make()
    t = feed(sup, 0.0, 1.0)
    for _ in range(4):
        sup.frame_rejected("RADAR_Header", t, FaultCode.INPUT_E2E)
        t = feed(sup, t, t + 0.01)
    assert sup.state == ControllerState.ACTIVE  # 4 < 5
    sup.frame_rejected("RADAR_Header", t, FaultCode.INPUT_E2E)
    st = sup.update(t, False)
    assert st.state == ControllerState.DEGRADED and st.fault == FaultCode.RADAR_LOST
    t = feed(sup, t + 0.01, t + 0.01 + 9 * 0.05)  # 9 good radar frames: not yet
    assert sup.monitors["RADAR_Header"].good_run == 9
    assert sup.state == ControllerState.DEGRADED
    feed(sup, t, t + 0.06)
    assert sup.state == ControllerState.ACTIVE


def test_errors_outside_the_window_do_not_accumulate():
    sup = make()
    t = feed(sup, 0.0, 1.0)
    for _ in range(8):
        sup.frame_rejected("IMU_Data", t, FaultCode.INPUT_E2E)
        t = feed(sup, t, t + 0.3)
    assert sup.state == ControllerState.ACTIVE


def test_safe_stop_resumes_only_after_the_cause_is_gone_long_enough():
    sup = make(resume_after_s=1.0)
    t = feed(sup, 0.0, 1.0)
    t = feed(sup, t, t + 0.2, skip={"LOC_Pose"})
    assert sup.state == ControllerState.SAFE_STOP
    t = feed(sup, t, t + 0.8)
    assert sup.state == ControllerState.SAFE_STOP
    feed(sup, t, t + 0.6)
    assert sup.state == ControllerState.ACTIVE


def test_safe_stop_holds_at_standstill():
    sup = make(resume_after_s=0.0)
    t = feed(sup, 0.0, 1.0)
    t = feed(sup, t, t + 0.2, skip={"LOC_Pose"})
    for name in CYCLES:
        sup.frame_ok(name, t)
    for _ in range(20):
        t += 0.02
        for name in CYCLES:
            sup.frame_ok(name, t)
        sup.update(t, standstill=True)
    assert sup.state == ControllerState.SAFE_STOP


def test_immediate_fault_latches():
    sup = make()
    t = feed(sup, 0.0, 1.0)
    sup.immediate_fault(FaultCode.SPOOFED_COMMAND)
    st = sup.update(t, False)
    assert st.state == ControllerState.FAULT and st.fault == FaultCode.SPOOFED_COMMAND
    feed(sup, t, t + 5.0)
    assert sup.state == ControllerState.FAULT


@pytest.mark.parametrize(
    ("kw", "limit", "fault"),
    [
        ("qp_fallback", 25, FaultCode.QP_FAILED),
        ("deadline_miss", 5, FaultCode.DEADLINE_OVERRUN),
        ("planner_failed", 25, FaultCode.PLANNER_FAILED),
    ],
)
def test_execution_faults_soft_disable_after_a_run(kw, limit, fault):
    sup = make()
    t = feed(sup, 0.0, 1.0)
    flags = {"qp_fallback": False, "deadline_miss": False, "planner_failed": False}
    for _ in range(limit - 1):
        sup.execution(**{**flags, kw: True})
        assert sup.update(t, False).state == ControllerState.ACTIVE
    sup.execution(**flags)  # one good cycle resets the run
    for _ in range(limit):
        sup.execution(**{**flags, kw: True})
    st = sup.update(t, False)
    assert st.state == ControllerState.SAFE_STOP and st.fault == fault


def test_unknown_supervised_message_rejected():
    with pytest.raises(ValueError):
        Supervisor(replace(SUP, messages={"NOPE": "degrade"}), CYCLES)


def test_the_ecus_own_stall_is_not_an_input_timeout():
    """300 ms without cycles (SIGSTOP): the frames queued meanwhile arrive in the first cycle
    after it; the gap is excused, a message that really stopped is still caught after it."""
    for excused in (True, False):
        sup = make()
        t = feed(sup, 0.0, 1.0)
        assert sup.state == ControllerState.ACTIVE
        # stalled from t to t + 0.3: no update and no frame handled
        t_resume = t + 0.3
        if excused:
            sup.excuse_stall(0.3)
        st = sup.update(t_resume, standstill=False)
        if excused:
            assert st.state == ControllerState.ACTIVE and st.fault == FaultCode.NONE
        else:
            assert st.state == ControllerState.FAULT  # EPS_Status timed out
    # after an excused stall, a message that stays silent still times out
    sup = make()
    t = feed(sup, 0.0, 1.0)
    sup.excuse_stall(0.3)
    feed(sup, t + 0.3, t + 0.6, skip={"LOC_Pose"})
    assert sup.state == ControllerState.SAFE_STOP and sup.fault == FaultCode.LOC_LOST
