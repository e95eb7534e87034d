"""What the control facade exchanges with a trajectory controller (LTV-MPC, linear MPC,
MacAdam's driver model): the Np-step references, the solution and the controller protocol."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from ecu.solvers.qp import QpInfo

__all__ = ["MpcReference", "MpcSolution", "TrajectoryController"]


@dataclass(frozen=True)
class MpcReference:
    """Np-step references: lateral position in the local frame of eq. 34 [m], speed [m/s]."""

    lateral_m: np.ndarray
    speed_mps: np.ndarray

    def __post_init__(self) -> None:
        if self.lateral_m.shape != self.speed_mps.shape or self.lateral_m.ndim != 1:
            raise ValueError("lateral_m and speed_mps must be 1-D arrays of equal length")


@dataclass(frozen=True)
class MpcSolution:
    """Result of one MPC cycle.

    ``inputs`` (Nc, 2): steering-wheel angle [rad] and wheel torque [N m] for the next Nc
    cycles (NaN if the QP failed); ``predicted_outputs`` (Np, 2): lateral position [m] and
    speed [m/s] predicted for those inputs, in the local frame of the cycle.
    """

    inputs: np.ndarray
    predicted_outputs: np.ndarray
    qp: QpInfo
    linearisation_points: int = 0
    predicted_states: np.ndarray | None = field(default=None, repr=False)

    @property
    def ok(self) -> bool:
        """A solution to apply: solved, or an accepted iterate of an exhausted budget."""
        return self.qp.usable


class TrajectoryController(Protocol):
    """What the control facade needs from a trajectory-following MPC."""

    prediction_horizon: int
    control_horizon: int

    def step(
        self, state: np.ndarray, reference: MpcReference, input_prev: np.ndarray
    ) -> MpcSolution: ...

    def reset(self) -> None: ...
