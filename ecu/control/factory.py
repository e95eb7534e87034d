"""The trajectory controller selected by configuration (§5.2: the LTV-MPC and its baselines)."""

from __future__ import annotations

from ecu.calib.control_config import ControlConfig
from ecu.calib.limits import Limits
from ecu.control.interface import TrajectoryController
from ecu.control.linear_mpc import Linear2DofMpc
from ecu.control.ltv_mpc import LtvMpc
from ecu.control.macadam import MacadamPreviewDriver
from ecu.control.model import ModelParameters

__all__ = ["make_controller"]


def make_controller(
    config: ControlConfig, params: ModelParameters, limits: Limits | None = None
) -> TrajectoryController:
    """The trajectory controller selected by ``config.controller``; the MPCs constrain their
    inputs to the run's ``limits`` (:mod:`ecu.calib.limits`; None: Table A1's bounds only)."""
    if config.controller == "ltv_mpc":
        return LtvMpc(config, params, limits)
    if config.controller == "linear_mpc_2dof":
        return Linear2DofMpc(config, params, limits)
    if config.controller == "macadam_preview":
        return MacadamPreviewDriver(config, params)
    raise ValueError(f"unknown controller {config.controller!r}")
