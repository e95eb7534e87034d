"""Schema of the ECU process calibration (``ecu/calib/data/ecu/ecu.yaml``): loop, supervision, input
plausibility, tactical thresholds, safe-stop and degraded-mode behaviour, and the files of the
control and planning calibrations."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

from ecu.calib.loader import load_dataclass, rng
from ecu.safety.plausibility import PlausibilityParams
from ecu.safety.supervision import SupervisionParams
from ecu.tactical.state_machine import TacticalParams


@dataclass(frozen=True)
class LoopParams:
    cycle_time_s: float = field(default=0.02, metadata=rng(gt=0, le=0.1))
    compute_budget_s: float = field(default=0.018, metadata=rng(gt=0))
    """Work that ends later than this after the cycle start sends the last safe command."""
    actuation_latency_s: float = field(default=0.0, metadata=rng(ge=0, le=0.2))
    """Realtime: the time from a measurement to its command taking effect, predicted over by
    the MPC (delay compensation); lockstep has no latency by its protocol."""
    tx_phase_s: float = field(default=0.0, metadata=rng(ge=0))
    """Realtime: the frames of a cycle are sent this long after its start (earlier work waits,
    later work sends at once), so that the command period does not vary with the compute
    time; 0 = as soon as computed. Adds this much latency to the commands."""
    planning_period_s: float = field(default=0.1, metadata=rng(gt=0))
    gc_in_slack: bool = True
    sched_fifo_priority: int | None = field(default=None, metadata=rng(ge=1, le=99))
    cpus: list[int] = field(default_factory=list, metadata=rng(ge=0))
    lock_memory: bool = False
    lockstep_sync_timeout_s: float = field(default=5.0, metadata=rng(gt=0))
    stall_trace_s: float | None = field(default=None, metadata=rng(gt=0))
    """Realtime diagnostics: a cycle still running this long after its start dumps the Python
    stacks of all threads to stderr (``faulthandler``, from a watchdog thread that needs no
    GIL); None = off."""

    def validate(self) -> None:
        if self.compute_budget_s > self.cycle_time_s:
            raise ValueError("compute_budget_s must not exceed cycle_time_s")
        if self.tx_phase_s > self.compute_budget_s:
            raise ValueError("tx_phase_s must not exceed compute_budget_s")


@dataclass(frozen=True)
class SafeStopParams:
    decel_mps2: float = field(default=2.0, metadata=rng(gt=0, le=6))
    jerk_mps3: float = field(default=2.5, metadata=rng(gt=0))


@dataclass(frozen=True)
class StandstillParams:
    engage_speed_mps: float = field(default=2.0, metadata=rng(gt=0))
    """Below this speed behind a stopped lead (or in a safe stop) the ECU brakes to a hold."""
    lead_stopped_speed_mps: float = field(default=0.5, metadata=rng(ge=0))
    hold_brake_torque_nm: float = field(default=2500.0, metadata=rng(gt=0))


@dataclass(frozen=True)
class DegradedParams:
    speed_factor: float = field(default=0.8, metadata=rng(gt=0, le=1))
    """Cautious speed: the desired speed is multiplied by this in DEGRADED."""


@dataclass(frozen=True)
class DrivingParams:
    desired_speed_mps: float = field(default=25.0, metadata=rng(gt=0, le=60))
    """Maximum speed of the run (scenario limit, paper: 25 m/s in Tests 3-4)."""
    lateral_accel_max_mps2: float = field(default=4.9, metadata=rng(gt=0, le=12))
    """Lateral acceleration the speed planner allows (paper: 0.5 g)."""
    planner_lateral_margin: float = field(default=0.95, metadata=rng(gt=0.5, le=1))
    """The speed planner plans to this fraction of ``lateral_accel_max_mps2``: replanning
    every 100 ms must not find the host above its own envelope in a bend (an infeasible start
    is flagged as a planner fallback)."""
    monitor_lateral_margin: float = field(default=1.3, metadata=rng(ge=1, le=3))
    """The output monitor's lateral-acceleration envelope is at least this times the planned
    limit (it must never clip a plan the planner considers feasible)."""


@dataclass(frozen=True)
class EcuConfig:
    control_config: str = "control.yaml"
    planning_config: str = "planning.yaml"
    loop: LoopParams = field(default_factory=LoopParams)
    supervision: SupervisionParams = field(default_factory=SupervisionParams)
    plausibility: PlausibilityParams = field(default_factory=PlausibilityParams)
    tactical: TacticalParams = field(default_factory=TacticalParams)
    safe_stop: SafeStopParams = field(default_factory=SafeStopParams)
    degraded: DegradedParams = field(default_factory=DegradedParams)
    standstill: StandstillParams = field(default_factory=StandstillParams)
    driving: DrivingParams = field(default_factory=DrivingParams)
    spoofed_frames_to_fault: int = field(default=3, metadata=rng(ge=1))
    source_dir: str = ""

    def path(self, name: str) -> Path:
        return Path(self.source_dir) / name


DEFAULT_ECU_CONFIG = Path(__file__).resolve().parent / "data" / "ecu" / "ecu.yaml"


def load_ecu_config(path: str | Path = DEFAULT_ECU_CONFIG) -> EcuConfig:
    cfg = load_dataclass(EcuConfig, path)
    return replace(cfg, source_dir=str(Path(path).resolve().parent))
