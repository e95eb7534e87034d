"""The HIL parts of a scenario file: ``ecu`` (how the ECU is started) and ``checks`` (what
the log must show). The world part is validated by :mod:`plant_sim.scenario`.

Example::

    ecu:
      desired_speed_mps: 25.0        # the scenario's speed limit for the ECU (paper: v <= 25)
      lateral_accel_max_mps2: 4.9    # paper: ay <= 0.5 g
      controller: ltv_mpc
    checks:
      tactical_sequence: [LANE_KEEP, FOLLOW, LANE_CHANGE, LANE_KEEP_PASS, RETURN_BACK, LANE_KEEP]
      max_speed_mps: {max: 25.5}
      max_abs_ay_mps2: {max: 4.9}
      ax_min_mps2: {min: -3.5}
      min_gap_m: {min: 2.0}

Always checked, unless a scenario overrides them: no collision, no road departure, zero E2E
errors, zero malformed log lines, zero deadline misses of the ECU's own (realtime runs only:
``deadline_misses_ecu``; a miss inside a stall of the whole machine, seen by the bench's
platform witness too, counts in ``deadline_misses_platform``; a scenario may bound the raw
``deadline_misses`` instead), and the ECU never on its fallback for more than
``max_fallback_fraction`` of the run.

Fault scenarios (``faults:``, see :mod:`plant_sim.faults`) add checks of the reaction, all
computed from the log::

    checks:
      allowed_controller_states: ['OFF', ACTIVE, SAFE_STOP]   # quote OFF: YAML reads it as false
      required_controller_states: [SAFE_STOP]      # each must appear
      reactions:                                   # time from the onset to the reaction
        - {onset_s: 5.0, controller_states: [SAFE_STOP], fault_code: INPUT_E2E, within_s: 0.1}
        - {onset_s: 5.0, onset: ecu_silent, plant_command_timeout: true, within_s: 0.15}
      diag_counters: {RxCounterErrors: {min: 5}}    # ADAS_Diag counters (highest value seen)
      steer_within_monitor: true      # command steps <= the monitor's rate limit x one cycle
      max_status_frames_per_cycle: 2  # no burst of catch-up cycles
      final_controller_states: [ACTIVE]   # the state at the end (control resumed)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from ecu.config import ConfigError, from_mapping, rng
from ecu.supervision import ControllerState, FaultCode
from ecu.tactical import TacticalState


@dataclass(frozen=True)
class Bound:
    min: float | None = None
    max: float | None = None

    def validate(self) -> None:
        if self.min is None and self.max is None:
            raise ConfigError("give min, max or both")


@dataclass(frozen=True)
class EcuSection:
    desired_speed_mps: float | None = None
    lateral_accel_max_mps2: float | None = None
    lateral_jerk_max_mps3: float | None = field(default=None, metadata=rng(gt=0))
    """The output monitor's lateral-jerk envelope (default: the calibration's ISO 11270 value,
    5 m/s^3, for lane keeping; a severe double lane change at 20 m/s needs more)."""
    controller: Literal["ltv_mpc", "linear_mpc_2dof", "macadam_preview"] | None = None
    planning: bool = True
    """False: track the road/lane reference directly (comparative study, paper Test 2)."""
    overtaking: bool = True
    """False: the tactical layer never changes lanes (pure following / ACC scenarios)."""
    config: str | None = None
    """An ECU calibration file other than config/ecu/ecu.yaml (relative to the scenario)."""

    def cli_args(self, source_dir: Path) -> list[str]:
        """The ``ecu`` options that run the ECU as this section says (``--map`` aside); the
        calibration file resolved against the scenario's folder ``source_dir``."""
        args: list[str] = []
        for flag, value in (
            ("--max-speed", self.desired_speed_mps),
            ("--max-lat-accel", self.lateral_accel_max_mps2),
            ("--max-lat-jerk", self.lateral_jerk_max_mps3),
            ("--controller", self.controller),
        ):
            if value is not None:
                args += [flag, str(value)]
        if not self.planning:
            args.append("--no-planning")
        if not self.overtaking:
            args.append("--no-overtaking")
        if self.config is not None:
            args += ["--config", str((source_dir / self.config).resolve())]
        return args


KPI_NAMES = (
    "duration_s", "max_speed_mps", "min_speed_mps", "ax_min_mps2", "ax_max_mps2",
    "max_abs_ay_mps2", "max_abs_yaw_rate_dps", "max_abs_lateral_error_m", "rms_lateral_error_m",
    "min_gap_m", "e2e_errors", "deadline_misses", "deadline_misses_ecu",
    "deadline_misses_platform", "lockstep_timeouts", "log_line_errors", "final_speed_mps",
)  # fmt: skip


def _check_names(names: list[str] | None, enum: type, path: str) -> None:
    for n in names or []:
        if n not in enum.__members__:
            raise ConfigError(
                f"unknown {enum.__name__} {n!r} (known: {', '.join(enum.__members__)})",
                field_path=path,
            )


@dataclass(frozen=True)
class ReactionCheck:
    """A reaction to a fault, timed from its onset to the first frame that shows it.

    ``onset``: ``scheduled`` = the fault's simulated time ``onset_s``; ``ecu_silent`` = the ECU's
    last status frame before it fell silent (stall, kill) after ``onset_s``, or for the plant's
    command timeout its last command frames (what that timeout runs from). The reaction: the
    first ADAS_Status whose controller state is in ``controller_states`` and whose fault code is
    ``fault_code`` (either optional), or the plant's ``SIM_Status.CmdTimeout``.
    """

    onset_s: float = field(metadata=rng(ge=0))
    within_s: float = field(metadata=rng(gt=0))
    onset: Literal["scheduled", "ecu_silent"] = "scheduled"
    controller_states: list[str] | None = None
    fault_code: str | None = None
    plant_command_timeout: bool = False

    def validate(self) -> None:
        if not (self.controller_states or self.fault_code or self.plant_command_timeout):
            raise ConfigError("give controller_states, fault_code or plant_command_timeout")
        if self.plant_command_timeout and (self.controller_states or self.fault_code):
            raise ConfigError(
                "plant_command_timeout is a reaction of its own", field_path="plant_command_timeout"
            )
        _check_names(self.controller_states, ControllerState, "controller_states")
        _check_names([self.fault_code] if self.fault_code else [], FaultCode, "fault_code")

    @property
    def label(self) -> str:
        if self.plant_command_timeout:
            what = "plant CmdTimeout"
        else:
            what = "/".join(self.controller_states or ["any"])
            what += f" {self.fault_code}" if self.fault_code else ""
        return f"reaction {what} after {self.onset} t={self.onset_s:g}s"


@dataclass(frozen=True)
class ChecksSection:
    collision: bool = False
    road_departure: bool = False
    tactical_sequence: list[str] | None = None
    """The exact sequence of tactical states while the ECU was in control."""
    tactical_prefix: list[str] | None = None
    """The sequence must start with these states (what happens after is free)."""
    limits: dict[str, Bound] = field(default_factory=dict)
    allowed_controller_states: list[str] = field(
        default_factory=lambda: ["OFF", "ACTIVE", "DEGRADED"]
    )
    """States the ECU may be in during the run (a safe stop or a fault fails a scenario that
    does not expect one)."""
    required_controller_states: list[str] = field(default_factory=list)
    final_controller_states: list[str] | None = None
    """The state of the ECU's last status frame while the plant ran must be one of these."""
    reactions: list[ReactionCheck] = field(default_factory=list)
    diag_counters: dict[str, Bound] = field(default_factory=dict)
    steer_within_monitor: bool = False
    max_status_frames_per_cycle: int | None = field(default=None, metadata=rng(ge=1))

    def validate(self) -> None:
        for name in ("allowed_controller_states", "required_controller_states"):
            _check_names(getattr(self, name), ControllerState, name)
        _check_names(self.final_controller_states, ControllerState, "final_controller_states")
        from dbc.codec import CanDatabase

        diag = set(CanDatabase().specs["ADAS_Diag"].signals) - {
            "DiagPage",
            "E2E_CRC",
            "E2E_Counter",
        }
        unknown_counters = set(self.diag_counters) - diag
        if unknown_counters:
            raise ConfigError(
                f"unknown counter(s) {', '.join(sorted(unknown_counters))} "
                f"(ADAS_Diag has: {', '.join(sorted(diag))})",
                field_path="diag_counters",
            )
        unknown = set(self.limits) - set(KPI_NAMES)
        if unknown:
            raise ConfigError(
                f"unknown KPI(s) {', '.join(sorted(unknown))} (known: {', '.join(KPI_NAMES)})",
                field_path="limits",
            )
        for name in (self.tactical_sequence or []) + (self.tactical_prefix or []):
            if name not in TacticalState.__members__:
                raise ConfigError(
                    f"unknown tactical state {name!r} (known: "
                    f"{', '.join(TacticalState.__members__)})",
                    field_path="tactical_sequence",
                )


def parse_sections(ecu: dict[str, Any], checks: dict[str, Any]) -> tuple[EcuSection, ChecksSection]:
    """Validate the ``ecu`` and ``checks`` mappings of a scenario; KPI bounds may be given at
    the top level of ``checks`` (``max_speed_mps: {max: 25}``)."""
    for name, section in (("ecu", ecu), ("checks", checks)):
        if section is not None and not isinstance(section, dict):
            raise ConfigError(f"expected a mapping, got {type(section).__name__}", field_path=name)
    e = from_mapping(EcuSection, ecu or {}, "ecu")
    raw = dict(checks or {})
    limits = raw.pop("limits", None)
    if limits is None:
        limits = {}
    if not isinstance(limits, dict):
        raise ConfigError(
            f"expected a mapping, got {type(limits).__name__}", field_path="checks.limits"
        )
    limits = dict(limits)
    for k in list(raw):
        if k in KPI_NAMES:
            limits[k] = raw.pop(k)
    raw["limits"] = limits
    c = from_mapping(ChecksSection, raw, "checks")
    return e, c


@dataclass(frozen=True)
class CheckResult:
    name: str
    value: Any
    limit: Any
    passed: bool

    def as_dict(self) -> dict[str, Any]:
        v = self.value
        if isinstance(v, float) and not math.isfinite(v):
            v = str(v)
        return {"name": self.name, "value": v, "limit": self.limit, "passed": self.passed}


def evaluate(
    kpis: dict[str, Any], checks: ChecksSection, *, realtime: bool, default_limits: bool = True
) -> list[CheckResult]:
    res = [
        CheckResult(name, kpis[name], want, kpis[name] == want)
        for name, want in (
            ("collision", checks.collision),
            ("road_departure", checks.road_departure),
        )
    ]
    limits = dict(checks.limits)
    if default_limits:
        limits.setdefault("e2e_errors", Bound(max=0))
        limits.setdefault("log_line_errors", Bound(max=0))
        if realtime and not {"deadline_misses", "deadline_misses_ecu"} & set(limits):
            # the ECU's own misses; those inside a stall of the whole machine, which the bench's
            # platform witness saw too, are reported (deadline_misses_platform) but not the
            # ECU's to answer for
            limits["deadline_misses_ecu"] = Bound(max=0)
    for name, b in limits.items():
        v = kpis.get(name, math.nan)
        ok = (
            isinstance(v, int | float)
            and math.isfinite(v)
            or (isinstance(v, float) and v == math.inf and b.max is None)
        )
        if b.min is not None:
            ok = ok and v >= b.min
        if b.max is not None:
            ok = ok and v <= b.max
        limit = {k: x for k, x in (("min", b.min), ("max", b.max)) if x is not None}
        res.append(CheckResult(name, v, limit, bool(ok)))
    seen = kpis.get("controller_states", [])
    allowed = checks.allowed_controller_states
    res.append(CheckResult("controller_states", seen, allowed, all(x in allowed for x in seen)))
    if checks.tactical_prefix is not None:
        seq = kpis["tactical_sequence"]
        n = len(checks.tactical_prefix)
        res.append(
            CheckResult("tactical_prefix", seq, checks.tactical_prefix,
                        seq[:n] == checks.tactical_prefix)
        )  # fmt: skip
    if checks.tactical_sequence is not None:
        seq = kpis["tactical_sequence"]
        res.append(
            CheckResult("tactical_sequence", seq, checks.tactical_sequence,
                        seq == checks.tactical_sequence)
        )  # fmt: skip
    return res


@dataclass(frozen=True)
class MonitorLimits:
    """The output monitor's limits the commands must respect (from the control calibration)."""

    steer_wheel_angle_max_rad: float
    steer_step_max_rad: float
    """Rate limit x one control cycle."""
    cycle_time_s: float


def evaluate_faults(
    run: Any, checks: ChecksSection, monitor: MonitorLimits | None
) -> tuple[list[CheckResult], list[dict[str, Any]]]:
    """The fault checks of a scenario, from its log: results and the measured reactions."""
    from hil_tests import kpi

    res: list[CheckResult] = []
    status = run.get("ADAS_Status")
    seen = (
        {ControllerState(int(x)).name for x in status["ControllerState"]} if len(status) else set()
    )
    for name in checks.required_controller_states:
        res.append(
            CheckResult(f"controller_state_reached:{name}", name in seen, True, name in seen)
        )
    if checks.final_controller_states is not None:
        plant = run.get("SIM_Status")
        end_t = plant.t[-1] if len(plant) else math.inf
        keep = status.t <= end_t + 1e-9 if len(status) else np.zeros(0, bool)
        if len(status):  # not the ECU's own shutdown frame
            keep &= status["FaultCode"] != int(FaultCode.SHUTDOWN)
        last = (
            ControllerState(int(status["ControllerState"][keep][-1])).name if np.any(keep) else None
        )
        res.append(
            CheckResult("final_controller_state", last, checks.final_controller_states,
                        last in checks.final_controller_states)
        )  # fmt: skip
    measured: list[dict[str, Any]] = []
    for r in checks.reactions:
        t0 = kpi.sim_to_log_time(run, r.onset_s)
        if r.onset == "ecu_silent" and r.plant_command_timeout:
            t0 = kpi.ecu_command_silence_onset(run, t0)  # what the plant's timeout runs from
        elif r.onset == "ecu_silent":
            t0 = kpi.ecu_silence_onset(run, t0)
        if r.plant_command_timeout:
            t1 = kpi.first_plant_timeout_time(run, t0) if math.isfinite(t0) else math.nan
        else:
            states = (
                [int(ControllerState[n]) for n in r.controller_states]
                if r.controller_states
                else None
            )
            code = int(FaultCode[r.fault_code]) if r.fault_code else None
            t1 = (
                kpi.first_status_time(
                    run,
                    t0,
                    states=states,
                    fault_code=code,
                    after_silence=r.onset == "ecu_silent",
                )  # fmt: skip
                if math.isfinite(t0)
                else math.nan
            )
        dt = t1 - t0
        ok = math.isfinite(dt) and dt <= r.within_s + 1e-9
        res.append(CheckResult(r.label, round(dt, 4) if math.isfinite(dt) else "never",
                               {"max": r.within_s}, ok))  # fmt: skip
        measured.append({"reaction": r.label, "measured_s": dt, "bound_s": r.within_s})
    counters = kpi.diag_counter_max(run)
    for name, b in checks.diag_counters.items():
        v = counters.get(name, math.nan)
        ok = math.isfinite(v) and (b.min is None or v >= b.min) and (b.max is None or v <= b.max)
        limit = {k: x for k, x in (("min", b.min), ("max", b.max)) if x is not None}
        res.append(CheckResult(f"diag:{name}", v, limit, bool(ok)))
    if checks.steer_within_monitor:
        if monitor is None:
            raise ValueError("steer_within_monitor needs the monitor's limits")
        sk = kpi.steer_command_kpis(run)
        tol = 1.05  # the measured angle in the log is up to one EPS frame (10 ms) older
        for key, limit in (
            ("max_steer_cmd_step_rad", monitor.steer_step_max_rad),
            ("engage_steer_jump_rad", monitor.steer_step_max_rad),
            ("max_abs_steer_cmd_rad", monitor.steer_wheel_angle_max_rad),
        ):
            v = sk[key]
            res.append(
                CheckResult(key.replace("_rad", "_deg"), round(math.degrees(v), 3),
                            {"max": round(math.degrees(limit * tol), 3)}, v <= limit * tol)
            )  # fmt: skip
    if checks.max_status_frames_per_cycle is not None:
        cycle = monitor.cycle_time_s if monitor is not None else 0.02
        n = kpi.max_status_frames_per_cycle(run, cycle)
        res.append(CheckResult("max_status_frames_per_cycle", n,
                               {"max": checks.max_status_frames_per_cycle},
                               n <= checks.max_status_frames_per_cycle))  # fmt: skip
    return res, measured
