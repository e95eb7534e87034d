"""Every check of every bundled scenario can fail (DESIGN.md §6: "A check that cannot fail is
worthless: each one is shown to fail on a perturbed log").

Three parts, none of them runs the HIL bench:

- **Every check, every scenario** (hil_tests/scenarios/*.yaml, with the defaults that
  ``evaluate`` adds): from KPIs (and synthetic logs for the fault checks) on which all of a
  scenario's checks pass, each check alone is pushed just beyond its bound, to a missing value,
  to a state or sequence it does not allow, to a reaction that comes late or never: it must
  fail, and the others must still pass. Each is also shown to pass just inside its bound.
  The test fails when a scenario has a check this file does not know how to break.
- **Perturbed recorded log**: the T4 reference log (hil_tests/reference), re-encoded frame by
  frame with valid E2E protection (dbc.codec.FramePacker): a collision bit, a road departure,
  a shifted lateral offset, a stopped traffic car, a dropped status message... each makes the
  check that guards it fail, judged as ``hil run`` judges (runner._judgement).
- **Representable**: a bound beyond what its DBC signal can carry (a saturating 8-bit counter)
  can never be crossed.
"""

from __future__ import annotations

import dataclasses
import gzip
import json
import math
from collections import Counter
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from dbc.codec import CanDatabase, FramePacker, e2e_crc
from ecu.safety.supervision import ControllerState, FaultCode
from ecu.tactical.state_machine import TacticalState
from hil_tests.checks import (
    Bound,
    ChecksSection,
    ReactionCheck,
    evaluate,
    evaluate_faults,
    parse_sections,
)
from hil_tests.kpi import RunLog, Series, read_run_log
from hil_tests.runner import (
    _exit_codes_ok,
    _judgement,
    frame_accounting,
    geometry_of,
    list_scenarios,
    scenario_monitor_limits,
    scenario_path,
    scenario_sections,
)
from plant_sim.scenario import load_scenario

REPO = Path(__file__).resolve().parents[1]
REFERENCE_LOG = REPO / "hil_tests" / "reference" / "t4_overtake_straight.log.gz"
SCENARIOS = list_scenarios()

COUNT_KPIS = frozenset({
    "frames", "log_line_errors", "e2e_errors", "lockstep_timeouts", "deadline_misses",
    "deadline_misses_ecu", "deadline_misses_platform", "cone_gates_hit",
    "monitor_interventions", "planner_failures",
})  # fmt: skip
"""KPIs that count: one more is the least step beyond a bound."""


def _load(name: str) -> tuple[object, ChecksSection, bool]:
    path = scenario_path(name)
    sc = load_scenario(path)
    _, checks = scenario_sections(path, sc)
    return sc, checks, sc.faults.mode == "realtime"


def _step(name: str, x: float) -> float:
    return 1.0 if name.split(".")[0] in COUNT_KPIS or name.startswith("diag:") else (
        1e-6 * max(1.0, abs(x)))  # fmt: skip


def _label(name: str, b: Bound) -> str:
    return name if b.during is None else f"{name}[{b.during.label}]"


def _inside(b: Bound) -> float:
    if b.min is not None and b.max is not None:
        return 0.5 * (b.min + b.max)
    return b.min if b.min is not None else b.max


def _put(kpis: dict, name: str, v) -> None:
    head, _, sub = name.partition(".")
    if sub:
        kpis[head] = {**kpis.get(head, {}), sub: v}
    else:
        kpis[head] = v


def _other_state(allowed: list[str]) -> str:
    return next(s for s in ControllerState.__members__ if s not in allowed)


# ============================================================ every check, every scenario
def _passing_kpis(checks: ChecksSection, realtime: bool) -> tuple[dict, dict]:
    """KPIs (whole run, per window) on which every KPI check of ``checks`` passes."""
    seq = checks.tactical_sequence or checks.tactical_prefix or ["LANE_KEEP"]
    kpis: dict = {
        "collision": checks.collision,
        "road_departure": checks.road_departure,
        "controller_states": list(checks.allowed_controller_states),
        "tactical_sequence": list(seq),
    }
    windowed: dict = {w: {} for w in checks.windows()}
    for name, b in checks.kpi_bounds(realtime=realtime):
        _put(kpis if b.during is None else windowed[b.during], name, _inside(b))
    return kpis, windowed


@pytest.mark.parametrize("name", SCENARIOS)
def test_every_kpi_check_of_every_scenario_can_fail(name):
    _, checks, realtime = _load(name)
    _break_every_kpi_check(name, checks, realtime)


def test_windowed_and_allow_missing_checks_can_fail_too():
    """The same on checks no bundled scenario has yet: windows, allow_missing, dict KPIs."""
    checks = parse_sections({}, {
        "tactical_prefix": ["FOLLOW"],
        "tactical_sequence": ["FOLLOW", "LANE_CHANGE", "LANE_KEEP_PASS"],
        "ax_min_mps2": [{"min": -3.5},
                        {"min": -2.0, "during": {"tactical": ["LANE_CHANGE"]}},
                        {"min": -1.0, "max": 1.0, "during": {"station_m": [100, 200],
                                                             "time_s": [2, 8]}}],
        "lane_deviation_max_m": {"max": 0.3, "during": {"tactical": ["LANE_CHANGE"]}},
        "min_ttc_s": {"min": 1.5, "allow_missing": True, "during": {"time_s": [0, 5]}},
        "cycle_compute_ms.p99": {"max": 10.0},
        "monitor_interventions": {"max": 0},
    })[1]  # fmt: skip
    _break_every_kpi_check("synthetic", checks, True)


def _break_every_kpi_check(name: str, checks: ChecksSection, realtime: bool) -> None:
    kpis, windowed = _passing_kpis(checks, realtime)

    def judge(k=None, w=None) -> dict:
        res = evaluate(k or kpis, checks, realtime=realtime, windowed=windowed if w is None else w)
        return {r.name: r for r in res}

    base = judge()
    assert all(r.passed for r in base.values()), (
        f"{name}: its checks cannot all pass at once: {[r for r in base.values() if not r.passed]}"
    )
    covered: set[str] = set()

    def fails(label: str, k=None, w=None, *, alone: bool = True, why: str = "") -> None:
        res = judge(k, w)
        assert not res[label].passed, f"{name}: {label} passed {why}: {res[label]}"
        if alone:
            others = [r for n, r in res.items() if n != label and not r.passed]
            assert not others, f"{name}: breaking {label} ({why}) broke {others}"
        covered.add(label)

    def passes(label: str, k=None, w=None, why: str = "") -> None:
        res = judge(k, w)
        assert res[label].passed, f"{name}: {label} failed {why}: {res[label]}"

    for flag, want in (("collision", checks.collision), ("road_departure", checks.road_departure)):
        fails(flag, {**kpis, flag: not want}, why=f"with {flag} {not want}")
        fails(flag, {**kpis, flag: None}, why="without SIM_Status (None)")

    for kpi_name, b in checks.kpi_bounds(realtime=realtime):
        label = _label(kpi_name, b)

        def at(v, b=b, kpi_name=kpi_name) -> tuple[dict, dict]:
            if b.during is None:
                k = dict(kpis)
                _put(k, kpi_name, v)
                return k, windowed
            w = {**windowed, b.during: dict(windowed[b.during])}
            _put(w[b.during], kpi_name, v)
            return kpis, w

        for side, bound, sign in (("min", b.min, -1.0), ("max", b.max, 1.0)):
            if bound is None:
                continue
            passes(label, *at(bound), why=f"at its {side} {bound}")
            beyond = bound + sign * _step(kpi_name, bound)
            fails(label, *at(beyond), why=f"at {beyond} (its {side} {bound})")
        for missing in (math.nan, math.inf, -math.inf, None):
            if b.allow_missing:
                passes(label, *at(missing), why=f"at {missing} (allow_missing)")
            else:
                fails(label, *at(missing), why=f"at {missing}")
        if b.during is not None:
            empty = {**windowed, b.during: None}
            if b.allow_missing:
                passes(label, kpis, empty, why="on an empty window (allow_missing)")
            else:
                fails(label, kpis, empty, alone=False, why="on an empty window")

    allowed = list(checks.allowed_controller_states)
    fails("controller_states", {**kpis, "controller_states": [*allowed, _other_state(allowed)]},
          why="with a state not allowed")  # fmt: skip
    fails("controller_states", {**kpis, "controller_states": []}, why="without status frames")
    seq = kpis["tactical_sequence"]
    if checks.tactical_sequence is not None:
        fails("tactical_sequence", {**kpis, "tactical_sequence": seq[:-1]},
              alone=checks.tactical_prefix is None or len(seq) > len(checks.tactical_prefix),
              why="one state short")  # fmt: skip
        fails("tactical_sequence", {**kpis, "tactical_sequence": [*seq, "FOLLOW"]},
              why="with one state more")  # fmt: skip
    if checks.tactical_prefix is not None:
        first = seq[0]
        swapped = [next(s for s in TacticalState.__members__ if s != first), *seq[1:]]
        fails("tactical_prefix", {**kpis, "tactical_sequence": swapped},
              alone=checks.tactical_sequence is None, why="starting otherwise")  # fmt: skip
        fails("tactical_prefix", {**kpis, "tactical_sequence": []},
              alone=checks.tactical_sequence is None, why="without any tactical state")  # fmt: skip
    assert covered == set(base), f"{name}: no mutation for {set(base) - covered}"


# ------------------------------------------------------------ fault checks on synthetic logs
DT = 0.02


def _series(t: np.ndarray, **cols) -> Series:
    return Series(t, {k: np.broadcast_to(np.asarray(v, float), t.shape).copy()
                      for k, v in cols.items()})  # fmt: skip


def _run(
    t_end: float = 12.0,
    *,
    ctrl: Callable[[np.ndarray], np.ndarray] | None = None,
    fault: Callable[[np.ndarray], np.ndarray] | None = None,
    silent: tuple[float, float] | None = None,
    cmd_timeout_from: float | None = None,
    diag: dict[str, float] | None = None,
    steer: Callable[[np.ndarray], np.ndarray] | None = None,
    eps: Callable[[np.ndarray], np.ndarray] | None = None,
    burst: int = 0,
) -> RunLog:
    """A log of the ECU's status and commands (every 20 ms; silent in ``silent``; ``burst``
    extra status frames 1 ms apart at 2 s) and the plant's status and EPS (every 10 ms)."""
    t = np.round(np.arange(0.0, t_end, DT), 6)
    if silent is not None:
        t = t[(t < silent[0]) | (t >= silent[1])]
    cs = ctrl(t) if ctrl else np.full(t.size, int(ControllerState.ACTIVE))
    fc = fault(t) if fault else np.zeros(t.size)
    engaged = np.isin(cs, [1, 2, 3]).astype(float)
    status = _series(t, ControllerState=cs, FaultCode=fc, TacticalState=0.0,
                     CycleComputeTime=0.0, QpSolveTime=0.0, DeadlineMissCount=0.0, CmdSource=0.0,
                     PlanValid=1.0)  # fmt: skip
    if burst:
        i = int(np.searchsorted(t, 2.0))
        extra = t[i] + 0.001 * np.arange(1, burst + 1)
        tt = np.sort(np.concatenate((t, extra)))
        status = Series(tt, {k: np.interp(tt, t, v) for k, v in status.values.items()})
    ts = np.round(np.arange(0.005, t_end, 0.01), 6)
    timeout = (ts >= cmd_timeout_from) if cmd_timeout_from is not None else np.zeros(ts.size)
    sim = _series(ts, Collision=0.0, RoadDeparture=0.0, CmdTimeout=timeout, SimTime=ts,
                  LockstepTimeouts=0.0, ImpactSpeed=0.0)  # fmt: skip
    angle = steer(t) if steer else np.zeros(t.size)
    series = {
        "ADAS_Status": status,
        "SIM_Status": sim,
        "ADAS_SteerCmd": _series(t, SteerWheelAngleReq=angle, SteerReqEnable=engaged),
        "ADAS_TorqueCmd": _series(
            t, DriveTorqueReq=0.0, BrakeTorqueReq=0.0, ThrottleReq=0.0, TorqueReqEnable=engaged
        ),  # fmt: skip
        "EPS_Status": _series(ts, SteerWheelAngle=eps(ts) if eps else np.zeros(ts.size)),
    }
    d = {
        k: Series(np.array([1.0]), {"value": np.array([float(v)])}) for k, v in (diag or {}).items()
    }
    return RunLog(series, {}, Counter(), {}, [], 0, d)


def _reaction_run(r: ReactionCheck, delay: float | None) -> RunLog:
    """A log in which ``r``'s reaction shows ``delay`` after its onset (None: never)."""
    silent = None
    t0 = r.onset_s
    if r.onset == "ecu_silent":  # the ECU falls silent 0.1 s after onset_s, for 0.1 s
        silent = (r.onset_s + 0.1, r.onset_s + 0.2)
        t0 = float(np.round(np.arange(0.0, silent[0], DT), 6)[-1])  # its last frame before
    at = None if delay is None else t0 + delay
    t_end = max(12.0, t0 + r.within_s + 1.0)
    if r.plant_command_timeout:
        return _run(t_end, silent=silent, cmd_timeout_from=at)
    want = int(ControllerState[r.controller_states[0]]) if r.controller_states else 1
    before = int(ControllerState.OFF) if want == int(ControllerState.ACTIVE) else 1
    code = int(FaultCode[r.fault_code]) if r.fault_code else 0
    late = math.inf if at is None else at - 1e-9
    return _run(
        t_end,
        silent=silent,
        ctrl=lambda t: np.where(t >= late, want, before),
        fault=lambda t: np.where(t >= late, code, 0),
    )


@pytest.fixture(scope="module")
def monitor():
    path = scenario_path("t4_overtake_straight")
    return scenario_monitor_limits(load_scenario(path), path)


def _fault_results(run: RunLog, checks: ChecksSection, monitor) -> dict:
    return {r.name: r for r in evaluate_faults(run, checks, monitor)[0]}


@pytest.mark.parametrize("name", [n for n in SCENARIOS if n.startswith("fault_")])
def test_every_fault_check_of_every_scenario_can_fail(name, monitor):
    _, checks, _ = _load(name)
    names = set(_fault_results(_run(), checks, monitor))
    assert names, name
    covered: set[str] = set()
    only = dataclasses.replace(
        checks, required_controller_states=[], final_controller_states=None, reactions=[],
        diag_counters={}, steer_within_monitor=False, max_status_frames_per_cycle=None,
    )  # fmt: skip

    def judge(label: str, run: RunLog, part: ChecksSection, want: bool, why: str) -> None:
        r = _fault_results(run, part, monitor)[label]
        assert r.passed is want, f"{name}: {label} {'failed' if want else 'passed'} {why}: {r}"
        if not want:
            covered.add(label)

    for state in checks.required_controller_states:
        part = dataclasses.replace(only, required_controller_states=[state])
        code = int(ControllerState[state])
        label = f"controller_state_reached:{state}"
        judge(label, _run(ctrl=lambda t, c=code: np.where(t >= 5.0, c, 1)), part, True, "shown")
        other = 0 if code == 1 else 1
        judge(label, _run(ctrl=lambda t, o=other: np.full(t.size, o)), part, False, "never shown")
    if checks.final_controller_states is not None:
        part = dataclasses.replace(only, final_controller_states=checks.final_controller_states)
        good = int(ControllerState[checks.final_controller_states[0]])
        bad = int(ControllerState[_other_state(checks.final_controller_states)])
        for state, want in ((good, True), (bad, False)):
            run = _run(ctrl=lambda t, s=state: np.where(t >= 8.0, s, 1))
            judge("final_controller_state", run, part, want, f"ending in {state}")
    for r in checks.reactions:
        part = dataclasses.replace(only, reactions=[r])
        judge(r.label, _reaction_run(r, 0.5 * r.within_s), part, True, "at half its bound")
        judge(r.label, _reaction_run(r, r.within_s + 0.03), part, False, "30 ms late")
        judge(r.label, _reaction_run(r, None), part, False, "never")
    for counter, b in checks.diag_counters.items():
        part = dataclasses.replace(only, diag_counters={counter: b})
        label = f"diag:{counter}"
        for side, bound, sign in (("min", b.min, -1), ("max", b.max, 1)):
            if bound is not None:
                judge(label, _run(diag={counter: bound}), part, True, f"at its {side}")
                judge(label, _run(diag={counter: bound + sign}), part, False, f"beyond its {side}")
        judge(label, _run(), part, b.allow_missing, "never reported")
    if checks.steer_within_monitor:
        part = dataclasses.replace(only, steer_within_monitor=True)
        step, top = monitor.steer_step_max_rad, monitor.steer_wheel_angle_max_rad
        for k, want in ((1.04, True), (1.06, False)):  # the check allows 5 % for the EPS lag
            jump = _run(steer=lambda t, k=k: np.where(t >= 5.0, k * step, 0.0))
            judge("max_steer_cmd_step_deg", jump, part, want, f"a step of {k} x the limit")
            engage = _run(steer=lambda t, k=k: np.full(t.size, k * step))
            judge("engage_steer_jump_deg", engage, part, want, f"engaging {k} x the limit away")

            def ramp(t, k=k):
                return np.minimum(0.5 * step * np.arange(t.size), k * top)

            far = _run(
                steer=ramp,
                eps=lambda ts, f=ramp: np.interp(ts, np.arange(0, 12, DT), f(np.arange(0, 12, DT))),
            )
            judge("max_abs_steer_cmd_deg", far, part, want, f"steering to {k} x the limit")
        silent = _run(ctrl=lambda t: np.zeros(t.size))  # never engaged: no enabled command
        for label in ("max_steer_cmd_step_deg", "engage_steer_jump_deg", "max_abs_steer_cmd_deg"):
            judge(label, silent, part, False, "without an enabled command")
    if checks.max_status_frames_per_cycle is not None:
        n = checks.max_status_frames_per_cycle
        part = dataclasses.replace(only, max_status_frames_per_cycle=n)
        judge("max_status_frames_per_cycle", _run(burst=n - 1), part, True, f"{n} in a cycle")
        judge("max_status_frames_per_cycle", _run(burst=n), part, False, f"{n + 1} in a cycle")
    assert covered == names, f"{name}: no mutation for {names - covered}"


# ------------------------------------------------------------ the runner's own checks
def test_the_runners_process_checks_can_fail(tmp_path):
    assert _exit_codes_ok({"plant": 0, "ecu": 0, "logger": -15})
    assert not _exit_codes_ok({"plant": 0, "ecu": 1})
    assert not _exit_codes_ok({"plant": -9, "ecu": 0})
    assert not _exit_codes_ok({"plant": 0, "ecu": 0, "ecu_killed0": 0})  # died of its own
    (tmp_path / "logger-stats.json").write_text(json.dumps({"frames": 100, "kernel_drops": 0}))
    (tmp_path / "ecu.out").write_text(json.dumps({"event": "frames_sent", "count": 40}) + "\n")
    for plant_sent, complete in ((60, True), (61, False)):
        (tmp_path / "plant.out").write_text(json.dumps({"plant": 1, "frames_sent": plant_sent}))
        acc = frame_accounting(tmp_path, {"plant": None, "ecu": None}, None)
        assert acc["complete"] is complete, acc


# ============================================================ perturbed recorded log
DB = CanDatabase()
Edit = Callable[[int, str, dict], dict | None]
"""(index of the frame among its message's, message name, SI values) -> new values; None
drops the frame; the same dict keeps it as it was."""


def perturbed_log(out: Path, edits: dict[str, Edit], extra_lines: tuple[str, ...] = ()) -> Path:
    """The reference log with the frames of the messages in ``edits`` re-encoded (SI values in,
    E2E CRC over the new payload, the frame's own alive counter kept): a log the judge
    cannot tell from a recorded one."""
    packer = FramePacker(DB)
    seen: Counter[str] = Counter()
    lines = []
    with gzip.open(REFERENCE_LOG, "rt") as fh:
        for line in fh:
            head, _, hexdata = line.rstrip("\n").rpartition("#")
            fid = int(head.rsplit(" ", 1)[1], 16)
            spec = DB.by_id.get(fid)
            if spec is None or spec.name not in edits:
                lines.append(line.rstrip("\n"))
                continue
            raw = bytes.fromhex(hexdata)
            name, values = DB.decode_si(fid, raw)
            i = seen[name]
            seen[name] += 1
            new = edits[name](i, name, dict(values))
            if new is None:
                continue
            data = bytearray(packer.encode(name, new).data)
            data[1] = (data[1] & 0xF0) | (raw[1] & 0x0F)  # the recorded alive counter
            data[0] = e2e_crc(data, spec.data_id)
            lines.append(f"{head}#{bytes(data).hex().upper()}")
    out.write_text("\n".join([*lines, *extra_lines]) + "\n")
    return out


def _at(frames: range | set, **values) -> Edit:
    """An edit that sets ``values`` in the frames with these indices."""

    def edit(i, _name, v):
        return {**v, **values} if i in frames else v

    return edit


@pytest.fixture(scope="module")
def t4():
    """T4's scenario with its duration cut to the recorded 15 s, and checks that all pass on
    the recorded log: T4's own, the tactical sequence being what those 15 s hold."""
    path = scenario_path("t4_overtake_straight")
    sc = dataclasses.replace(load_scenario(path), duration_s=15.0)
    checks = parse_sections(sc.ecu, RECORDED_LOG_CHECKS)[1]
    return sc, path, checks


RECORDED_LOG_CHECKS = {
    "tactical_sequence": ["FOLLOW", "LANE_CHANGE", "LANE_KEEP_PASS"],
    "max_speed_mps": {"max": 25.5},
    "max_abs_ay_mps2": {"max": 4.9},
    "max_abs_yaw_rate_dps": {"max": 8.0},
    "ax_min_mps2": {"min": -2.95},
    "ax_max_mps2": {"max": 2.0},
    "min_gap_m": {"min": 5.0},
    "max_abs_lateral_error_m": {"max": 0.3},
}
"""The checks the recorded-log perturbations are made for: the first 15 s of T4 pass all of
them. (T4's own, stricter bounds from the paper fail on this log where open issues are to fix
it; every bundled check, those included, is shown live by the bound mutations above.)"""


def _judge(log: Path, t4) -> dict:
    sc, path, checks = t4
    verdict = _judgement(read_run_log(log), sc, path, checks, None, False)
    return {c["name"]: c for c in verdict["checks"]}


def test_the_recorded_log_passes_t4s_checks_and_an_unchanged_copy_too(t4, tmp_path):
    res = _judge(REFERENCE_LOG, t4)
    assert all(c["passed"] for c in res.values()), [c for c in res.values() if not c["passed"]]
    copy = perturbed_log(
        tmp_path / "same.log", {n: _at(set()) for n in ("SIM_Status", "SIM_TruthAccel")}
    )
    assert _judge(copy, t4) == {**res}


_payload = bytearray(8)
_payload[0] = e2e_crc(_payload, DB.specs["SIM_Status"].data_id) ^ 0xFF
BAD_CRC_LINE = f"(0000000007.000000) vcan0 303#{_payload.hex().upper()}"
"""A SIM_Status frame (0x303) whose CRC is wrong."""

MID = range(250, 253)
"""Truth frames (50 Hz) 5.00-5.04 s into the run: the ECU engaged, the host following."""

PERTURBATIONS = {
    # check -> (what the log says now, edits, extra log lines)
    "collision": ("one SIM_Status frame with Collision=1", {"SIM_Status": _at({700},
                  Collision=1)}, ()),
    "road_departure": ("one SIM_Status frame with RoadDeparture=1",
                       {"SIM_Status": _at({700}, RoadDeparture=1)}, ()),
    "max_speed_mps": ("the true speed 26 m/s for 60 ms", {"SIM_TruthMotion": _at(MID,
                      TruthVx=26.0)}, ()),
    "max_abs_ay_mps2": ("ay 5.0 m/s² for 60 ms", {"SIM_TruthAccel": _at(MID, TruthAy=5.0)}, ()),
    "max_abs_yaw_rate_dps": ("a yaw rate of 9 deg/s for 60 ms",
                             {"SIM_TruthMotion": _at(MID, TruthYawRate=math.radians(9.0))}, ()),
    "ax_min_mps2": ("ax -3.0 m/s² for 60 ms", {"SIM_TruthAccel": _at(MID, TruthAx=-3.0)}, ()),
    "ax_max_mps2": ("ax 2.1 m/s² for 60 ms", {"SIM_TruthAccel": _at(MID, TruthAx=2.1)}, ()),
    "max_abs_lateral_error_m": ("the true offset 0.4 m to the left, all run", {
        "SIM_TruthAccel": lambda i, n, v: {**v, "TruthOffset": v["TruthOffset"] + 0.4}}, ()),
    "e2e_errors": ("one SIM_Status frame with a bad CRC", {}, (BAD_CRC_LINE,)),
    "log_line_errors": ("one malformed line", {}, ("(0000000007.000000) vcan0 303#ZZ",)),
    "controller_states": ("one ADAS_Status frame with SAFE_STOP",
                          {"ADAS_Status": _at({350}, ControllerState=3)}, ()),
    "tactical_sequence": ("one ADAS_Status frame with LANE_KEEP while following",
                          {"ADAS_Status": _at({100}, TacticalState=0)}, ()),
    "aeb_activations": ("one ADAS_Diag frame turned into page 8 with AebActivations=1",
                        {"ADAS_Diag": _at({700}, DiagPage=8, AebActivations=1)}, ()),
}  # fmt: skip


@pytest.mark.parametrize("check", list(PERTURBATIONS))
def test_a_perturbed_recorded_log_fails_the_check(check, t4, tmp_path):
    what, edits, extra = PERTURBATIONS[check]
    log = perturbed_log(tmp_path / "perturbed.log", edits, extra)
    res = _judge(log, t4)
    assert not res[check]["passed"], f"{check} passed with {what}: {res[check]}"
    if check not in ("e2e_errors", "log_line_errors"):
        assert res["e2e_errors"]["passed"], f"{what}: re-encoded frames must be valid"


def test_every_check_of_t4_is_perturbed(t4):
    """The recorded-log mutations cover each of T4's checks (the duration aside)."""
    names = set(_judge(REFERENCE_LOG, t4)) - {"ran_to_the_end"}
    assert names - set(PERTURBATIONS) == {"min_gap_m"}  # the next test


def test_a_stopped_car_ahead_fails_the_gap(t4, tmp_path):
    """The obstacle's true station put 3.2 m (bumper to bumper) ahead of the host for two of
    its frames (100 ms), while the host follows it: the gap falls below T4's 5 m."""
    sc, _, _ = t4
    run = read_run_log(REFERENCE_LOG)
    acc, tr = run.get("SIM_TruthAccel"), run.traffic[0]
    k0 = int(np.searchsorted(tr.t, acc.t[MID.start]))
    host_s = np.interp(tr.t[k0 : k0 + 2], acc.t, acc["TruthStation"])
    half = 0.5 * (sc.traffic[0].length_m + geometry_of(sc).host_length_m)
    seen = Counter()

    def edit(_i, _n, v):
        if v["VehicleIndex"] != 0 or not v["TrafficValid"]:
            return v
        k = seen["obstacle"]
        seen["obstacle"] += 1
        if k0 <= k < k0 + 2:
            return {**v, "TrafficStation": float(host_s[k - k0]) + half + 3.2}
        return v

    res = _judge(perturbed_log(tmp_path / "gap.log", {"SIM_TrafficTruth": edit}), t4)
    assert not res["min_gap_m"]["passed"], res["min_gap_m"]
    assert res["min_gap_m"]["value"] == pytest.approx(3.2, abs=0.3)


def test_no_sim_status_fails_collision_and_road_departure_as_missing(t4, tmp_path):
    res = _judge(perturbed_log(tmp_path / "nostatus.log", {"SIM_Status": lambda *a: None}), t4)
    for flag in ("collision", "road_departure"):
        assert (res[flag]["value"], res[flag]["passed"]) == (None, False), res[flag]


def test_no_ecu_status_fails_the_state_checks(t4, tmp_path):
    res = _judge(perturbed_log(tmp_path / "noecu.log", {"ADAS_Status": lambda *a: None}), t4)
    assert not res["controller_states"]["passed"]
    assert not res["tactical_sequence"]["passed"]


def test_the_run_cut_short_fails_ran_to_the_end(t4):
    sc, path, checks = t4
    run = read_run_log(REFERENCE_LOG)
    for duration, want in ((15.0, True), (15.2, False)):
        verdict = _judgement(run, dataclasses.replace(sc, duration_s=duration), path, checks,
                             None, False)  # fmt: skip
        (c,) = [c for c in verdict["checks"] if c["name"] == "ran_to_the_end"]
        assert c["passed"] is want, c


def test_windowed_checks_fail_on_the_perturbed_window_only(t4, tmp_path):
    """ax -3.0 for 60 ms while following: the FOLLOW window's check fails, the lane change's
    does not."""
    sc, path, checks = t4
    raw = {"ax_min_mps2": [{"min": -2.95, "during": {"tactical": ["FOLLOW"]}},
                           {"min": -2.95, "during": {"tactical": ["LANE_CHANGE"]}}]}  # fmt: skip
    windowed = (sc, path, parse_sections({}, raw)[1])
    log = perturbed_log(tmp_path / "ax.log", {"SIM_TruthAccel": _at(MID, TruthAx=-3.0)})
    before, after = _judge(REFERENCE_LOG, windowed), _judge(log, windowed)
    for label in ("ax_min_mps2[tactical=FOLLOW]", "ax_min_mps2[tactical=LANE_CHANGE]"):
        assert before[label]["passed"], before[label]
    assert not after["ax_min_mps2[tactical=FOLLOW]"]["passed"]
    assert after["ax_min_mps2[tactical=LANE_CHANGE]"]["passed"]


# ============================================================ representable bounds
SOURCE = {
    "deadline_misses": ("ADAS_Status", "DeadlineMissCount", False),
    "deadline_misses_ecu": ("ADAS_Status", "DeadlineMissCount", False),
    "lockstep_timeouts": ("SIM_Status", "LockstepTimeouts", False),
    "ax_min_mps2": ("SIM_TruthAccel", "TruthAx", False),
    "ax_max_mps2": ("SIM_TruthAccel", "TruthAx", False),
    "max_abs_ay_mps2": ("SIM_TruthAccel", "TruthAy", True),
    "max_abs_yaw_rate_dps": ("SIM_TruthMotion", "TruthYawRate", True),
    "impact_speed_mps": ("SIM_Status", "ImpactSpeed", False),
}
"""KPI -> the DBC signal it is the extreme of (message, signal, of its absolute value)."""

UNREPRESENTABLE: dict[tuple[str, str], str] = {}
"""Known checks that cannot fail (the lead sets honest bounds): strict xfail."""


def _signal_range(message: str, signal: str, absolute: bool) -> tuple[float, float]:
    s = DB.specs[message].signals[signal]
    lo, hi = s.minimum * s.si_factor, s.maximum * s.si_factor
    if signal == "TruthYawRate":  # the KPI is in deg/s, the DBC unit
        lo, hi = s.minimum, s.maximum
    return (0.0, max(abs(lo), abs(hi))) if absolute else (lo, hi)


def _bounded_by_signal():
    for name in SCENARIOS:
        _, checks, realtime = _load(name)
        items = [(k, b) for k, b in checks.kpi_bounds(realtime=realtime) if k in SOURCE]
        items += [(f"diag:{k}", b) for k, b in checks.diag_counters.items()]
        for kpi_name, b in items:
            why = UNREPRESENTABLE.get((name, kpi_name))
            marks = [pytest.mark.xfail(reason=why, strict=True)] if why else []
            yield pytest.param(name, kpi_name, b, marks=marks, id=f"{name}-{kpi_name}")


@pytest.mark.parametrize(("scenario", "kpi_name", "bound"), list(_bounded_by_signal()))
def test_a_bound_can_be_crossed_by_what_its_signal_carries(scenario, kpi_name, bound):
    if kpi_name.startswith("diag:"):
        lo, hi = _signal_range("ADAS_Diag", kpi_name[5:], False)
    else:
        lo, hi = _signal_range(*SOURCE[kpi_name])
    if bound.min is not None:
        assert bound.min - _step(kpi_name, bound.min) >= lo, (
            f"{scenario}: {kpi_name} >= {bound.min}: the signal cannot go below {lo}"
        )
    if bound.max is not None:
        assert bound.max + _step(kpi_name, bound.max) <= hi, (
            f"{scenario}: {kpi_name} <= {bound.max}: the signal cannot go above {hi}"
        )


LATE_UNFAILABLE: dict[tuple[str, str], str] = {}
"""Known reaction bounds that reach past the end of the run: strict xfail."""


def _reactions():
    for name in SCENARIOS:
        sc, checks, _ = _load(name)
        for r in checks.reactions:
            why = LATE_UNFAILABLE.get((name, r.label))
            marks = [pytest.mark.xfail(reason=why, strict=True)] if why else []
            yield pytest.param(name, sc.duration_s, r, marks=marks, id=f"{name}-{r.label}")


@pytest.mark.parametrize(("scenario", "duration_s", "reaction"), list(_reactions()))
def test_a_reaction_can_be_late_within_the_run(scenario, duration_s, reaction):
    """A reaction's bound ends before the run does: a late reaction is in the log to fail."""
    assert reaction.onset_s + reaction.within_s < duration_s, (
        f"{scenario}: {reaction.label} within {reaction.within_s} s reaches past the end "
        f"({duration_s} s): only a reaction that never comes can fail it"
    )
