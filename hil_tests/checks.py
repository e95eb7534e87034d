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

KPI bounds
----------
Every KPI of :func:`hil_tests.kpi.compute_kpis` that is a number can be bounded
(:data:`KPI_NAMES`; the p50/p99/max of ``cycle_compute_ms`` and ``qp_solve_ms`` are named
``cycle_compute_ms.p99`` and so on), at the top level of ``checks`` or under
``checks.limits``. A bound is a mapping ``{min: A, max: B, during: WINDOW, allow_missing:
BOOL}`` (``min``, ``max`` or both), or a list of such mappings for several checks of one KPI
over different windows::

    checks:
      lane_deviation_max_m: {max: 0.5}              # the whole run
      ax_min_mps2:                                  # one KPI, two windows
        - {min: -3.5}
        - {min: -2.0, during: {tactical: [LANE_KEEP]}}
      max_abs_ay_mps2:
        max: 3.0
        during: {tactical: [LANE_CHANGE, RETURN_BACK], station_m: [100.0, 300.0]}
      jerk_long_max_mps3: {max: 5.0, during: {time_s: [2.0, 10.0]}}
      min_ttc_s: {min: 1.5, allow_missing: true}    # no vehicle ahead at all: passes

``during`` restricts the KPI to the samples inside a window of the run (the KPI is computed
on the full series and then restricted, :func:`hil_tests.kpi.compute_kpis` ``window``);
several keys intersect:

- ``tactical: [STATE, ...]``: while the ECU's status frames show one of these tactical states
  with the ECU engaged (ACTIVE, DEGRADED or SAFE_STOP), from each such frame to the next;
- ``station_m: [a, b]``: while the host's true station (``SIM_TruthAccel.TruthStation``) is
  in [a, b];
- ``time_s: [a, b]``: seconds from the run's first truth frame.
- ``speed_mps: [a, b]``: while the host's true speed over ground is in [a, b] (the speed bands
  in which ISO 15622 states the ACC's limits).

A windowed check is named ``KPI[WINDOW]`` in the report, for example
``ax_min_mps2[tactical=LANE_KEEP]`` or
``max_abs_ay_mps2[tactical=LANE_CHANGE|RETURN_BACK, station_m=100..300]``. Two bounds of one
KPI must have different windows.

A check has to be able to fail: a value that is NaN, infinite or not computed at all (no
evidence in the log: no radar target for a time to collision, no ``SIM_Status`` frame for a
collision) or a window without any sample fails the check, unless the bound says
``allow_missing: true`` (then it passes; write beside it why the scenario may lack that
evidence). ``collision`` and ``road_departure`` fail when the log cannot say (no
``SIM_Status`` frame). A typo'd KPI name is refused with the list of the known names.

Defaults
--------
Always checked, unless a scenario overrides them: no collision, no road departure, zero E2E
errors, zero malformed log lines, no AEB activation (``aeb_activations``: a scenario that
expects collision mitigation to brake bounds it itself), zero deadline misses of the ECU's
own (realtime runs only: ``deadline_misses_ecu``; a miss inside a stall of the whole
machine, seen by the bench's platform witness too, counts in ``deadline_misses_platform``; a
scenario may bound the raw ``deadline_misses`` instead), and the ECU's controller states within
``allowed_controller_states`` (default: any of OFF, ACTIVE, DEGRADED). A scenario's own bound
of one of these KPIs replaces the default. Every numeric KPI except those of the whole run
(:data:`RUN_KPIS`: E2E errors, log lines, deadline misses, frames, duration) takes a window.

Every check is shown to be able to fail: tests/test_check_mutation.py breaks each check of
each bundled scenario (a value just beyond its bound, a missing value, a collision, another
tactical sequence, a late reaction, a perturbed recorded log); the slow scenario suite prints
each check's measured value against its bound and fails a check that still passes with its
bound moved to just beyond the value (:func:`check_margins`).

Fault checks
------------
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

Each of these fails, too, when the log holds no evidence for it (no enabled steering command,
no status frame).
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from dbc.enums import ControllerState, FaultCode, TacticalState
from ecu.calib.control_config import MonitorLimits
from ecu.calib.ecu_config import DrivingParams
from ecu.calib.loader import ConfigError, field_bounds, from_mapping, rng

Intervals = tuple[tuple[float, float], ...]
"""Time intervals ``(t0, t1)`` on a run log's time base (simulated seconds in lockstep)."""


def _check_names(names: Iterable[str] | None, enum: type, path: str) -> None:
    for n in names or []:
        if n not in enum.__members__:
            raise ConfigError(
                f"unknown {enum.__name__} {n!r} (known: {', '.join(enum.__members__)})",
                field_path=path,
            )


@dataclass(frozen=True)
class Window:
    """Where in the run a KPI is checked (``during:``); the keys given intersect."""

    tactical: tuple[str, ...] | None = None
    """Tactical states (any of them) while the ECU is engaged."""
    station_m: tuple[float, ...] | None = None
    """``[a, b]``: the host's true station in [a, b]."""
    time_s: tuple[float, ...] | None = None
    """``[a, b]``: seconds from the run's first truth frame."""
    speed_mps: tuple[float, ...] | None = None
    """``[a, b]``: the host's true speed over ground in [a, b] (ISO 15622's bands)."""

    def validate(self) -> None:
        if all(getattr(self, k) is None for k in ("tactical", "station_m", "time_s", "speed_mps")):
            raise ConfigError("give tactical, station_m, time_s or speed_mps")
        if self.tactical is not None:
            if not self.tactical:
                raise ConfigError("give at least one tactical state", field_path="tactical")
            _check_names(self.tactical, TacticalState, "tactical")
        for name in ("station_m", "time_s", "speed_mps"):
            iv = getattr(self, name)
            if iv is None:
                continue
            if len(iv) != 2 or not iv[0] < iv[1]:
                raise ConfigError(f"expected [a, b] with a < b, got {list(iv)}", field_path=name)
        if self.time_s is not None and self.time_s[0] < 0:
            raise ConfigError(
                f"must start at or after 0, got {self.time_s[0]:g}", field_path="time_s"
            )

    @property
    def label(self) -> str:
        """``tactical=A|B, station_m=a..b, time_s=a..b`` (the part given)."""
        parts = []
        if self.tactical is not None:
            parts.append("tactical=" + "|".join(self.tactical))
        for name in ("station_m", "time_s", "speed_mps"):
            iv = getattr(self, name)
            if iv is not None:
                parts.append(f"{name}={iv[0]:g}..{iv[1]:g}")
        return ", ".join(parts)

    def as_dict(self) -> dict[str, list]:
        return {
            k: list(v)
            for k, v in (("tactical", self.tactical), ("station_m", self.station_m),
                         ("time_s", self.time_s), ("speed_mps", self.speed_mps))
            if v is not None
        }  # fmt: skip


@dataclass(frozen=True)
class Bound:
    """A bound of one KPI: ``min`` and/or ``max``, optionally over a window (``during``).

    ``allow_missing``: a value the log cannot give (NaN, infinite, not computed) or an empty
    window passes; without it, it fails."""

    min: float | None = None
    max: float | None = None
    during: Window | None = None
    allow_missing: bool = False

    def validate(self) -> None:
        if self.min is None and self.max is None:
            raise ConfigError("give min, max or both")
        if self.min is not None and self.max is not None and self.min > self.max:
            raise ConfigError(f"min {self.min:g} is above max {self.max:g}")

    @property
    def limit(self) -> dict[str, float]:
        """The bound as the report shows it: ``{"min": a, "max": b}`` (those given)."""
        return {k: x for k, x in (("min", self.min), ("max", self.max)) if x is not None}

    def holds(self, value: float) -> bool:
        """Whether a finite ``value`` is within the bound."""
        return (self.min is None or value >= self.min) and (self.max is None or value <= self.max)


def bounds_just_beyond(bound: Bound, value: float) -> list[Bound]:
    """For each side of ``bound``, the same bound with that side moved to just beyond the
    finite ``value``: a check of ``value`` against each of them must fail (the bound-margin
    report of the scenario suite shows with it that a passing check is live)."""
    step = 1e-6 * max(1.0, abs(value))
    out = []
    if bound.min is not None:
        out.append(dataclasses.replace(bound, min=value + step, max=None, allow_missing=False))
    if bound.max is not None:
        out.append(dataclasses.replace(bound, min=None, max=value - step, allow_missing=False))
    return out


@dataclass(frozen=True)
class EcuSection:
    """A scenario's ``ecu`` section: the ``ecu`` options of its run, in the ranges ``ecu``
    itself accepts (those of the calibration keys they override)."""

    desired_speed_mps: float | None = field(
        default=None, metadata=rng(**field_bounds(DrivingParams, "desired_speed_mps"))
    )
    lateral_accel_max_mps2: float | None = field(
        default=None, metadata=rng(**field_bounds(DrivingParams, "lateral_accel_max_mps2"))
    )
    lateral_jerk_max_mps3: float | None = field(
        default=None, metadata=rng(**field_bounds(MonitorLimits, "lateral_jerk_max_mps3"))
    )
    """The output monitor's lateral-jerk envelope (default: the calibration's ISO 11270 value,
    5 m/s^3, for lane keeping; a severe double lane change at 20 m/s needs more)."""
    controller: Literal["ltv_mpc", "linear_mpc_2dof", "macadam_preview"] | None = None
    planning: bool = True
    """False: track the road/lane reference directly (comparative study, paper Test 2)."""
    overtaking: bool = True
    """False: the tactical layer never changes lanes (pure following / ACC scenarios)."""
    config: str | None = None
    """An ECU calibration file other than ecu/calib/data/ecu/ecu.yaml (relative to the scenario)."""
    calibration: dict[str, Any] = field(default_factory=dict)
    """Single calibration values by dotted path, each passed as ``ecu --set PATH=VALUE``:
    ``ecu.PATH`` in ecu/calib/data/ecu/ecu.yaml, ``control.PATH`` in control.yaml,
    ``planning.PATH`` in planning.yaml (``{control.acc.accel_min_mps2: -3.5,
    ecu.safe_stop.decel_mps2: 3.0}``); an unknown path or a value out of its range is the
    calibration loader's error."""

    def validate(self) -> None:
        from ecu.calib.overrides import split_path

        for path, value in self.calibration.items():
            try:
                split_path(path)
            except ValueError as exc:
                raise ConfigError(str(exc), field_path=f"calibration.{path}") from None
            if value is None:
                raise ConfigError("give a value", field_path=f"calibration.{path}")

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
        for path, value in self.calibration.items():
            args += ["--set", f"{path}={_yaml_scalar(value)}"]
        return args


def _yaml_scalar(value: Any) -> str:
    """``value`` as the YAML text ``ecu --set`` parses back to it (flow style, one line)."""
    import yaml

    return (
        yaml.safe_dump(value, default_flow_style=True, width=10**6)
        .strip()
        .removesuffix("\n...")
        .removesuffix("...")
        .strip()
    )


KPI_NAMES = (
    # the run
    "duration_s", "frames", "log_line_errors", "e2e_errors", "lockstep_timeouts",
    "deadline_misses", "deadline_misses_ecu", "deadline_misses_platform",
    "cycle_compute_ms.p50", "cycle_compute_ms.p99", "cycle_compute_ms.max",
    "qp_solve_ms.p50", "qp_solve_ms.p99", "qp_solve_ms.max",
    # motion
    "max_speed_mps", "min_speed_mps", "final_speed_mps", "ax_min_mps2", "ax_max_mps2",
    "max_abs_ay_mps2", "max_abs_yaw_rate_dps", "jerk_long_max_mps3", "jerk_lat_max_mps3",
    # path following
    "lane_deviation_max_m", "lane_deviation_rms_m", "course_deviation_max_m",
    "course_deviation_rms_m", "plan_tracking_error_max_m", "max_abs_lateral_error_m",
    "rms_lateral_error_m",
    "road_edge_margin_min_m", "cone_gates_hit", "max_gate_excursion_m",
    # other vehicles
    "min_clearance_m", "min_gap_m", "min_ttc_s", "min_time_headway_s", "collision_time_s",
    "impact_speed_mps",
    # the ECU's own
    "monitor_interventions", "planner_failures",
    # collision mitigation (#17)
    "aeb_activations", "fcw_time_s",
)  # fmt: skip
"""The KPIs a scenario can bound: every numeric KPI of :func:`hil_tests.kpi.compute_kpis`
(a dict of numbers as ``NAME.KEY``). tests/test_checks.py holds this list to what
``compute_kpis`` returns on a real log."""

RUN_KPIS = (
    "duration_s", "frames", "log_line_errors", "e2e_errors", "deadline_misses",
    "deadline_misses_ecu", "deadline_misses_platform",
)  # fmt: skip
"""KPIs of the run as a whole (counted over every frame, or its length): they have no window.
tests/test_checks.py holds this list, too, to what ``compute_kpis`` does with a window."""

OWN_CHECK_KPIS = (
    "collision", "road_departure", "plant_command_timeout", "tactical_sequence",
    "controller_states", "e2e_errors_by_message", "deadline_miss_attribution",
)  # fmt: skip
"""The other KPIs of :func:`hil_tests.kpi.compute_kpis`: not numbers; checked by their own
checks (``collision``, ``tactical_sequence``, ``allowed_controller_states``, the reactions)
or reported only."""


def kpi_value(kpis: Mapping[str, Any], name: str) -> Any:
    """The value of KPI ``name`` (``NAME.KEY`` for a dict of numbers); None if not computed."""
    head, _, key = name.partition(".")
    v = kpis.get(head)
    if key:
        return v.get(key) if isinstance(v, Mapping) else None
    return v


def is_measured(v: Any) -> bool:
    """A finite number (not a bool): the log gave the KPI a value."""
    return isinstance(v, numbers.Real) and not isinstance(v, bool) and math.isfinite(v)


def _known_kpis() -> str:
    return ", ".join(KPI_NAMES)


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
class KnownFailure:
    """A check of a bundled scenario that fails today for a reason an open issue is to fix.

    The bound stays as its source says (never loosened to the measured value): the run still
    fails and says so; the scenario suite marks such a run xfail with the measured value and
    this cause, and fails on any failure not declared."""

    cause: str
    issue: int = field(metadata=rng(ge=1))

    def validate(self) -> None:
        if not self.cause.strip():
            raise ConfigError("say why the check fails", field_path="cause")


@dataclass(frozen=True)
class ChecksSection:
    collision: bool = False
    road_departure: bool = False
    tactical_sequence: list[str] | None = None
    """The exact sequence of tactical states while the ECU was in control."""
    tactical_prefix: list[str] | None = None
    """The sequence must start with these states (what happens after is free)."""
    limits: dict[str, tuple[Bound, ...]] = field(default_factory=dict)
    """KPI name -> its bounds (one per window); see the module docstring."""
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
    known_failures: dict[str, KnownFailure] = field(default_factory=dict)
    """Check name (as reported, windowed ones with their window) -> why it fails today."""

    def validate(self) -> None:
        for name in ("allowed_controller_states", "required_controller_states"):
            _check_names(getattr(self, name), ControllerState, name)
        _check_names(self.final_controller_states, ControllerState, "final_controller_states")
        if set(ControllerState.__members__) <= set(self.allowed_controller_states):
            raise ConfigError(
                "lists every controller state: the check could not fail",
                field_path="allowed_controller_states",
            )
        for name in ("allowed_controller_states", "final_controller_states"):
            if getattr(self, name) == []:
                raise ConfigError("give at least one state", field_path=name)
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
        for name, b in self.diag_counters.items():
            if b.during is not None:
                raise ConfigError(
                    "a counter is checked on its highest value in the run: no window",
                    field_path=f"diag_counters.{name}.during",
                )
        self.validate_limits()
        for name in ("tactical_sequence", "tactical_prefix"):
            seq = getattr(self, name)
            if seq == []:
                raise ConfigError("give at least one state", field_path=name)
            for state in seq or []:
                if state not in TacticalState.__members__:
                    raise ConfigError(
                        f"unknown tactical state {state!r} (known: "
                        f"{', '.join(TacticalState.__members__)})",
                        field_path=name,
                    )

    def validate_limits(self) -> None:
        """The KPI bounds: known KPIs; no window on a KPI of the whole run."""
        unknown = set(self.limits) - set(KPI_NAMES)
        if unknown:
            raise ConfigError(
                f"unknown KPI(s) {', '.join(sorted(unknown))} (known: {_known_kpis()})",
                field_path="limits",
            )
        for name, bounds in self.limits.items():
            for i, b in enumerate(_as_bounds(bounds)):
                if name in RUN_KPIS and b.during is not None:
                    where = f"[{i}]" if isinstance(bounds, tuple | list) and len(bounds) > 1 else ""
                    raise ConfigError(
                        f"a KPI of the whole run has no window (run KPIs: {', '.join(RUN_KPIS)})",
                        field_path=f"limits.{name}{where}.during",
                    )

    def kpi_bounds(self, *, realtime: bool, default_limits: bool = True) -> list[tuple[str, Bound]]:
        """Every KPI bound that :func:`evaluate` checks, in order: the scenario's, then the
        defaults it does not replace (zero E2E errors and malformed log lines, no AEB
        activation; realtime: zero deadline misses of the ECU's own)."""
        out = [(name, b) for name, bounds in self.limits.items() for b in _as_bounds(bounds)]
        if default_limits:
            whole_run = {name for name, b in out if b.during is None}
            for name in ("e2e_errors", "log_line_errors"):
                if name not in whole_run:
                    out.append((name, Bound(max=0)))
            if "aeb_activations" not in whole_run:
                # no false activation of collision mitigation (issue #17); a log of an ECU
                # without it (no ADAS_Diag page 8: an older recording) has nothing to say
                out.append(("aeb_activations", Bound(max=0, allow_missing=True)))
            if realtime and not {"deadline_misses", "deadline_misses_ecu"} & whole_run:
                # the ECU's own misses; those inside a stall of the whole machine, which the
                # bench's platform witness saw too, are reported (deadline_misses_platform)
                # but not the ECU's to answer for
                out.append(("deadline_misses_ecu", Bound(max=0)))
        return out

    def windows(self) -> list[Window]:
        """The distinct windows of the KPI bounds, in order of appearance."""
        out: list[Window] = []
        for _, bounds in self.limits.items():
            for b in _as_bounds(bounds):
                if b.during is not None and b.during not in out:
                    out.append(b.during)
        return out


def _as_bounds(bounds: Bound | Sequence[Bound]) -> tuple[Bound, ...]:
    return (bounds,) if isinstance(bounds, Bound) else tuple(bounds)


def _parse_bound(value: Any, path: str) -> Bound:
    """One bound; its window converted on its own, so that an error in it names its key."""
    if isinstance(value, dict) and value.get("during") is not None:
        rest = {k: v for k, v in value.items() if k != "during"}
        window = from_mapping(Window, value["during"], f"{path}.during")
        b = from_mapping(Bound, rest, path)
        return dataclasses.replace(b, during=window)
    return from_mapping(Bound, value, path)


def _parse_bounds(name: str, value: Any, path: str) -> tuple[Bound, ...]:
    """A KPI's bound, or its list of bounds (one per window)."""
    if isinstance(value, list):
        if not value:
            raise ConfigError("give at least one bound", field_path=path)
        out = tuple(_parse_bound(v, f"{path}[{i}]") for i, v in enumerate(value))
    else:
        out = (_parse_bound(value, path),)
    seen: dict[Window | None, int] = {}
    for i, b in enumerate(out):
        if b.during in seen:
            raise ConfigError(
                f"the same window as [{seen[b.during]}] "
                f"({'the whole run' if b.during is None else b.during.label}): give one bound "
                "with min and max",
                field_path=f"{path}[{i}]",
            )
        seen[b.during] = i
    return out


def parse_sections(ecu: dict[str, Any], checks: dict[str, Any]) -> tuple[EcuSection, ChecksSection]:
    """Validate the ``ecu`` and ``checks`` mappings of a scenario; KPI bounds may be given at
    the top level of ``checks`` (``max_speed_mps: {max: 25}``) or under ``checks.limits``."""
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
    limits = {str(k): v for k, v in limits.items()}
    unknown = sorted(set(limits) - set(KPI_NAMES))
    if unknown:
        raise ConfigError(
            f"unknown KPI(s) {', '.join(unknown)} (known: {_known_kpis()})",
            field_path="checks.limits",
        )
    fields = {f.name for f in dataclasses.fields(ChecksSection)}
    for k in list(raw):
        if str(k) in KPI_NAMES:
            if str(k) in limits:
                raise ConfigError(
                    "bounded both here and under checks.limits: give one",
                    field_path=f"checks.{k}",
                )
            limits[str(k)] = raw.pop(k)
    unknown = sorted(set(map(str, raw)) - fields)
    if unknown:
        raise ConfigError(
            f"unknown key(s) {', '.join(unknown)} (allowed: {', '.join(sorted(fields))}; "
            f"or a KPI: {_known_kpis()})",
            field_path="checks",
        )
    bounds = {k: _parse_bounds(k, v, f"checks.limits.{k}") for k, v in limits.items()}
    c = dataclasses.replace(from_mapping(ChecksSection, raw, "checks"), limits=bounds)
    try:
        c.validate_limits()
    except ConfigError as exc:
        raise ConfigError(_strip_path(exc), field_path=f"checks.{exc.field_path}") from None
    return e, c


def _strip_path(exc: ConfigError) -> str:
    prefix = f"{exc.field_path}: "
    msg = str(exc)
    return msg[len(prefix) :] if msg.startswith(prefix) else msg


@dataclass(frozen=True)
class CheckResult:
    name: str
    value: Any
    limit: Any
    """A bound ``{"min": a, "max": b}`` (those given), a list (the allowed states of
    ``controller_states`` and ``final_controller_state``: a set; of ``tactical_sequence`` and
    ``tactical_prefix``: a sequence), or the value wanted."""
    passed: bool
    window: dict[str, Any] | None = None
    """The window of a windowed KPI check (:meth:`Window.as_dict`); the name is then
    ``KPI[label]``."""
    allow_missing: bool = False
    """The bound's ``allow_missing``: a value the log could not give passed."""

    @property
    def kpi(self) -> str:
        """The KPI or check name without the window (``ax_min_mps2[tactical=FOLLOW]`` ->
        ``ax_min_mps2``)."""
        return self.name.split("[", 1)[0] if self.window is not None else self.name

    def as_dict(self) -> dict[str, Any]:
        v = self.value
        if isinstance(v, float) and not math.isfinite(v):
            v = str(v)
        out = {"name": self.name, "value": v, "limit": self.limit, "passed": self.passed}
        if self.window is not None:
            out["window"] = self.window
        if self.allow_missing:
            out["allow_missing"] = True
        return out


EMPTY_WINDOW = "empty window"
"""The value of a windowed check whose window holds no part of the run."""

WindowedKpis = Mapping[Window, Mapping[str, Any] | None]
"""The KPIs of each window (:func:`windowed_kpis`); None for an empty window."""


def check_bound(
    name: str, bound: Bound, kpis: Mapping[str, Any], windowed: WindowedKpis | None = None
) -> CheckResult:
    """One KPI bound: over the whole run from ``kpis``, over a window from ``windowed``."""
    w = bound.during
    if w is None:
        label, v = name, kpi_value(kpis, name)
    else:
        if windowed is None or w not in windowed:
            raise ValueError(f"{name}: no KPIs computed for the window {w.label}")
        wk = windowed[w]
        label = f"{name}[{w.label}]"
        v = EMPTY_WINDOW if wk is None else kpi_value(wk, name)
    ok = bound.holds(v) if is_measured(v) else bound.allow_missing
    if isinstance(v, np.generic):
        v = v.item()
    window = None if w is None else w.as_dict()
    return CheckResult(label, v, bound.limit, bool(ok), window, bound.allow_missing)


def evaluate(
    kpis: Mapping[str, Any],
    checks: ChecksSection,
    *,
    realtime: bool,
    default_limits: bool = True,
    windowed: WindowedKpis | None = None,
) -> list[CheckResult]:
    """The checks on a run's KPIs (the fault checks on its log: :func:`evaluate_faults`).

    ``windowed``: the KPIs of each window of ``checks`` (:func:`windowed_kpis`); needed when
    a bound has one."""
    res = []
    for name, want in (("collision", checks.collision), ("road_departure", checks.road_departure)):
        v = kpis.get(name)  # None: no SIM_Status frame, the log cannot say
        res.append(CheckResult(name, v, want, isinstance(v, bool | np.bool_) and bool(v) == want))
    for name, b in checks.kpi_bounds(realtime=realtime, default_limits=default_limits):
        res.append(check_bound(name, b, kpis, windowed))
    seen = list(kpis.get("controller_states") or [])
    allowed = checks.allowed_controller_states
    res.append(
        CheckResult("controller_states", seen, list(allowed),
                    bool(seen) and all(x in allowed for x in seen))
    )  # fmt: skip
    if checks.tactical_prefix is not None:
        seq = list(kpis.get("tactical_sequence") or [])
        n = len(checks.tactical_prefix)
        res.append(
            CheckResult("tactical_prefix", seq, checks.tactical_prefix,
                        seq[:n] == checks.tactical_prefix)
        )  # fmt: skip
    if checks.tactical_sequence is not None:
        seq = list(kpis.get("tactical_sequence") or [])
        res.append(
            CheckResult("tactical_sequence", seq, checks.tactical_sequence,
                        seq == checks.tactical_sequence)
        )  # fmt: skip
    return res


# ---------------------------------------------------------------------- windows


def _intersect(a: Intervals, b: Intervals) -> Intervals:
    out = []
    for a0, a1 in a:
        for b0, b1 in b:
            lo, hi = max(a0, b0), min(a1, b1)
            if lo <= hi:
                out.append((lo, hi))
    return tuple(sorted(out))


def window_intervals(run: Any, window: Window) -> Intervals:
    """The time intervals of ``run`` (a :class:`hil_tests.kpi.RunLog`) inside ``window``, as
    :mod:`hil_tests.kpi` defines each key (:func:`~hil_tests.kpi.tactical_window`,
    :func:`~hil_tests.kpi.station_window`, :func:`~hil_tests.kpi.time_window`), intersected;
    empty when no part of the run lies inside."""
    from hil_tests import kpi

    parts: list[Intervals] = []
    if window.tactical is not None:
        parts.append(tuple(kpi.tactical_window(run, window.tactical)))
    if window.station_m is not None:
        parts.append(tuple(kpi.station_window(run, *window.station_m)))
    if window.time_s is not None:
        parts.append(tuple(kpi.time_window(run, *window.time_s)))
    if window.speed_mps is not None:
        parts.append(tuple(kpi.speed_window(run, *window.speed_mps)))
    out = parts[0]
    for p in parts[1:]:
        out = _intersect(out, p)
    return tuple((a, b) for a, b in out if math.isfinite(a) and math.isfinite(b))


def known_failure_notes(
    results: list[dict[str, Any]], known: Mapping[str, KnownFailure]
) -> tuple[list[str], list[str]]:
    """Annotate the report's failed checks that the scenario declares as known failures
    (``known_failure: {cause, issue}``); return the names of the failures not declared and of
    the declared checks that were not reported at all (a stale or misspelt declaration)."""
    names = {r["name"] for r in results}
    unexpected = []
    for r in results:
        if r["passed"]:
            continue
        k = known.get(r["name"])
        if k is None:
            unexpected.append(r["name"])
        else:
            r["known_failure"] = {"cause": k.cause, "issue": k.issue}
    return unexpected, sorted(set(known) - names)


def windowed_kpis(
    run: Any, checks: ChecksSection, compute: Callable[[Intervals], Mapping[str, Any]]
) -> dict[Window, Mapping[str, Any] | None]:
    """The KPIs of each window of ``checks``: ``compute(intervals)`` (the runner passes
    :func:`hil_tests.kpi.compute_kpis` with ``window=intervals``); None for a window that
    holds no part of the run."""
    out: dict[Window, Mapping[str, Any] | None] = {}
    for w in checks.windows():
        iv = window_intervals(run, w)
        out[w] = compute(iv) if iv else None
    return out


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
            CheckResult("final_controller_state", last, list(checks.final_controller_states),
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
        v = counters.get(name, math.nan)  # NaN: no ADAS_Diag page carried it
        ok = b.holds(v) if is_measured(v) else b.allow_missing
        res.append(CheckResult(f"diag:{name}", v, b.limit, bool(ok), None, b.allow_missing))
    if checks.steer_within_monitor:
        if monitor is None:
            raise ValueError("steer_within_monitor needs the monitor's limits")
        sk = kpi.steer_command_kpis(run)
        cmd = run.get("ADAS_SteerCmd")
        enabled = int(np.sum(cmd["SteerReqEnable"] > 0)) if len(cmd) else 0
        # no evidence, no pass: the KPIs are 0 without enabled commands (or without the
        # measured angle an engagement is compared with)
        missing = {
            "max_steer_cmd_step_rad": "no two enabled steering commands" if enabled < 2 else "",
            "engage_steer_jump_rad": "no enabled steering command" if enabled < 1
            else "no EPS_Status" if not len(run.get("EPS_Status")) else "",
            "max_abs_steer_cmd_rad": "no enabled steering command" if enabled < 1 else "",
        }  # fmt: skip
        tol = 1.05  # the measured angle in the log is up to one EPS frame (10 ms) older
        for key, limit in (
            ("max_steer_cmd_step_rad", monitor.steer_step_max_rad),
            ("engage_steer_jump_rad", monitor.steer_step_max_rad),
            ("max_abs_steer_cmd_rad", monitor.steer_wheel_angle_max_rad),
        ):
            v = sk[key]
            res.append(
                CheckResult(key.replace("_rad", "_deg"),
                            missing[key] or round(math.degrees(v), 3),
                            {"max": round(math.degrees(limit * tol), 3)},
                            not missing[key] and v <= limit * tol)
            )  # fmt: skip
    if checks.max_status_frames_per_cycle is not None:
        cycle = monitor.cycle_time_s if monitor is not None else 0.02
        n = kpi.max_status_frames_per_cycle(run, cycle)
        has = len(status) > 0
        res.append(CheckResult("max_status_frames_per_cycle", n if has else "no ADAS_Status",
                               {"max": checks.max_status_frames_per_cycle},
                               has and n <= checks.max_status_frames_per_cycle))  # fmt: skip
    return res, measured


# ---------------------------------------------------------------------- bound margins


@dataclass(frozen=True)
class Margin:
    """A check of a run against its bound, and whether it is live on that run."""

    name: str
    value: Any
    limit: Any
    live: bool | None
    """True: the same check with its bound moved to just beyond the measured value fails
    (the check can fail on what this ECU produced); False: it still passes (a dead check);
    None: not tried (no measured number, or not a bound: a flag, a sequence)."""
    note: str = ""


def check_margins(
    run: Any,
    results: Sequence[Mapping[str, Any]],
    kpis: Mapping[str, Any],
    checks: ChecksSection,
    *,
    realtime: bool,
    monitor: MonitorLimits | None,
) -> list[Margin]:
    """Each check of a judged run (``results``: the report's ``checks``, ``kpis``: its KPIs;
    ``run`` its log) with the measured value, the bound, and whether the check fails when its
    bound is moved to just beyond that value: the proof, on a real run, that the check is
    wired to what it measures. How far the bound lies from the value is for a human to judge
    (a bound far beyond anything the ECU can produce passes this and is still worthless)."""
    from hil_tests import kpi

    by_name = {r["name"]: r for r in results}
    out: list[Margin] = []
    bare = ChecksSection(allowed_controller_states=list(ControllerState.__members__)[:1])

    def fails(res: list[CheckResult], name: str) -> bool:
        return not next(r for r in res if r.name == name).passed

    for name, b in checks.kpi_bounds(realtime=realtime):
        label = name if b.during is None else f"{name}[{b.during.label}]"
        r = by_name.get(label)
        v = r["value"] if r else None
        if isinstance(v, str):
            v = float(v) if v in ("nan", "inf", "-inf") else v
        if not is_measured(v):
            out.append(Margin(label, v, b.limit, None, "no measured value"))
            continue
        windowed = {b.during: {name: v}} if b.during is not None else None
        live = all(
            fails(
                evaluate(
                    {name: v},
                    dataclasses.replace(bare, limits={name: (nb,)}),
                    realtime=realtime,
                    default_limits=False,
                    windowed=windowed,
                ),
                label,
            )  # fmt: skip
            for nb in bounds_just_beyond(b, float(v))
        )
        out.append(Margin(label, v, b.limit, live))
    for flag in ("collision", "road_departure"):
        out.append(Margin(flag, kpis.get(flag), getattr(checks, flag), None, "a flag"))
    seen = list(kpis.get("controller_states") or [])
    allowed = checks.allowed_controller_states
    if seen:
        fewer = [s for s in allowed if s != seen[-1]]
        res = evaluate(kpis, dataclasses.replace(bare, allowed_controller_states=fewer),
                       realtime=realtime, default_limits=False)  # fmt: skip
        out.append(Margin("controller_states", seen, allowed, fails(res, "controller_states"),
                          f"without {seen[-1]}"))  # fmt: skip
    else:
        out.append(Margin("controller_states", seen, allowed, None, "no status frame"))
    for name in ("tactical_prefix", "tactical_sequence"):
        want = getattr(checks, name)
        if want is not None:
            out.append(Margin(name, kpis.get("tactical_sequence"), want, None, "a sequence"))

    only = dataclasses.replace(
        checks, required_controller_states=[], final_controller_states=None, reactions=[],
        diag_counters={}, steer_within_monitor=False, max_status_frames_per_cycle=None,
    )  # fmt: skip

    def faults_fail(part: ChecksSection, name: str, mon: MonitorLimits | None = monitor) -> bool:
        return fails(evaluate_faults(run, part, mon)[0], name)

    for state in checks.required_controller_states:
        n = f"controller_state_reached:{state}"
        out.append(Margin(n, by_name.get(n, {}).get("value"), True, None, "a presence"))
    if checks.final_controller_states is not None:
        r = by_name.get("final_controller_state", {})
        last = r.get("value")
        fewer = [s for s in checks.final_controller_states if s != last]
        live = (
            faults_fail(dataclasses.replace(only, final_controller_states=fewer),
                        "final_controller_state")
            if last is not None and fewer
            else None
        )  # fmt: skip
        out.append(Margin("final_controller_state", last, checks.final_controller_states, live))
    for rc in checks.reactions:
        v = by_name.get(rc.label, {}).get("value")
        if not is_measured(v) or v <= 1e-4:
            out.append(Margin(rc.label, v, {"max": rc.within_s}, None, "no measured time"))
            continue
        tight = dataclasses.replace(rc, within_s=float(v) - 1e-4)
        live = faults_fail(dataclasses.replace(only, reactions=[tight]), tight.label)
        out.append(Margin(rc.label, v, {"max": rc.within_s}, live))
    counters = kpi.diag_counter_max(run)
    for counter, b in checks.diag_counters.items():
        v = counters.get(counter, math.nan)
        n = f"diag:{counter}"
        if not is_measured(v):
            out.append(Margin(n, v, b.limit, None, "no measured value"))
            continue
        live = all(
            faults_fail(dataclasses.replace(only, diag_counters={counter: nb}), n)
            for nb in bounds_just_beyond(b, v)
        )
        out.append(Margin(n, v, b.limit, live))
    if checks.steer_within_monitor and monitor is not None:
        sk = kpi.steer_command_kpis(run)
        part = dataclasses.replace(only, steer_within_monitor=True)
        tol = 1.05
        for key, field_name in (
            ("max_steer_cmd_step_rad", "steer_step_max_rad"),
            ("engage_steer_jump_rad", "steer_step_max_rad"),
            ("max_abs_steer_cmd_rad", "steer_wheel_angle_max_rad"),
        ):
            n, v = key.replace("_rad", "_deg"), sk[key]
            limit = by_name.get(n, {}).get("limit")
            if v <= 1e-9:
                out.append(Margin(n, 0.0, limit, None, "nothing measured"))
                continue
            mon = dataclasses.replace(monitor, **{field_name: v / tol * (1 - 1e-6)})
            out.append(Margin(n, round(math.degrees(v), 3), limit, faults_fail(part, n, mon)))
    if checks.max_status_frames_per_cycle is not None:
        n_max = checks.max_status_frames_per_cycle
        v = by_name.get("max_status_frames_per_cycle", {}).get("value")
        name = "max_status_frames_per_cycle"
        if isinstance(v, int) and v >= 2:
            part = dataclasses.replace(only, max_status_frames_per_cycle=v - 1)
            out.append(Margin(name, v, {"max": n_max}, faults_fail(part, name)))
        else:
            out.append(Margin(name, v, {"max": n_max}, None, "one frame a cycle: the floor"))
    return out
