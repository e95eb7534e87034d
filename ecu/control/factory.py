"""The trajectory controller selected by configuration (§5.2: the LTV-MPC and its baselines)."""

from __future__ import annotations

from ecu.calib.control_config import ControlConfig
from ecu.control.interface import TrajectoryController
from ecu.control.linear_mpc import Linear2DofMpc
from ecu.control.ltv_mpc import LtvMpc
from ecu.control.macadam import MacadamPreviewDriver
from ecu.control.model import ModelParameters

__all__ = ["make_controller"]


def make_controller(config: ControlConfig, params: ModelParameters) -> TrajectoryController:
    """The trajectory controller selected by ``config.controller``."""
    if config.controller == "ltv_mpc":
        return LtvMpc(config, params)
    if config.controller == "linear_mpc_2dof":
        return Linear2DofMpc(config, params)
    if config.controller == "macadam_preview":
        return MacadamPreviewDriver(config, params)
    raise ValueError(f"unknown controller {config.controller!r}")
