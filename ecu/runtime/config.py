"""The run's configuration, resolved once before the core is built: the loaded calibrations
(through the :mod:`ecu.calib` loaders) with the command line's overrides applied, frozen
(:class:`ecu.core.CoreConfig`). The core never reads a file or rewrites its configuration.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Literal

from dbc.codec import CanDatabase
from ecu.calib.control_config import ControlConfig, load_control_config
from ecu.calib.ecu_config import EcuConfig
from ecu.calib.planning_config import load_planning_config
from ecu.core import BusTiming, CoreConfig

NODE = "ADAS_ECU"
ControllerName = Literal["ltv_mpc", "linear_mpc_2dof", "macadam_preview"]


@dataclass(frozen=True)
class Overrides:
    """Per-run settings from the command line (the scenario's ``ecu`` section)."""

    desired_speed_mps: float | None = None
    lateral_accel_max_mps2: float | None = None
    lateral_jerk_max_mps3: float | None = None
    """The output monitor's lateral jerk envelope instead of the calibration's (scenario)."""
    controller: ControllerName | None = None
    planning: bool = True
    overtaking: bool = True


def resolve_config(
    config: EcuConfig, overrides: Overrides | None = None, *, lockstep: bool
) -> CoreConfig:
    """The core's configuration: ``config`` and the control and planning calibrations it names,
    with ``overrides`` applied. Lockstep has no actuation latency (by its protocol) and no
    compute budget (its cycles wait for the plant, not for a clock)."""
    ov = overrides or Overrides()
    lat_accel_max = (
        ov.lateral_accel_max_mps2
        if ov.lateral_accel_max_mps2 is not None
        else config.driving.lateral_accel_max_mps2
    )
    control = _control_config(
        load_control_config(config.path(config.control_config)), config, ov, lat_accel_max
    )
    return CoreConfig(
        ecu=config,
        control=control,
        planning=load_planning_config(config.path(config.planning_config)),
        desired_speed_mps=(
            ov.desired_speed_mps
            if ov.desired_speed_mps is not None
            else config.driving.desired_speed_mps
        ),
        lateral_accel_max_mps2=lat_accel_max,
        path_planning=ov.planning,
        overtaking=ov.overtaking,
        actuation_latency_s=0.0 if lockstep else config.loop.actuation_latency_s,
        compute_budget_s=None if lockstep else config.loop.compute_budget_s,
    )


def _control_config(
    control: ControlConfig, config: EcuConfig, ov: Overrides, lat_accel_max: float
) -> ControlConfig:
    if ov.controller is not None:
        control = replace(control, controller=ov.controller)
    # the output monitor's lateral envelope must admit what the planner may plan (ISO 11270
    # defaults are for lane keeping; the paper's tests plan up to 0.5 g), plus a margin
    envelope = lat_accel_max * config.driving.monitor_lateral_margin
    monitor = control.monitor
    if envelope > monitor.lateral_accel_max_mps2:
        monitor = replace(monitor, lateral_accel_max_mps2=envelope)
    if ov.lateral_jerk_max_mps3 is not None:
        monitor = replace(monitor, lateral_jerk_max_mps3=ov.lateral_jerk_max_mps3)
    return replace(control, monitor=monitor)


def bus_timing(db: CanDatabase, node: str = NODE) -> BusTiming:
    """The bus contract's timing the core needs (:class:`ecu.core.BusTiming`)."""
    return BusTiming(
        message_cycle_times_s={
            s.name: s.cycle_time_s for s in db.specs.values() if node in s.receivers
        },
        plan_points_period_s=db.specs["ADAS_PlanPoint"].cycle_time_s,
    )
