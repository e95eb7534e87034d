"""The §5.2 baselines' P speed loop (linear 2-DOF MPC, MacAdam's preview driver)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from ecu.control.model import ModelParameters

__all__ = ["SpeedLoop"]


class _SpeedLoopConfig(Protocol):
    """A baseline's calibration section with the speed-loop fields."""

    @property
    def speed_gain_per_s(self) -> float: ...
    @property
    def accel_min_mps2(self) -> float: ...
    @property
    def accel_max_mps2(self) -> float: ...


@dataclass(frozen=True)
class SpeedLoop:
    """The baselines' P speed loop: wheel torque ``r_w (m a + F_res(u))`` for
    ``a = K (u_ref - u)`` clipped to the acceleration limits, then to the torque bounds."""

    params: ModelParameters
    gain_per_s: float
    accel_min_mps2: float
    accel_max_mps2: float
    torque_bounds_nm: tuple[float, float]

    @classmethod
    def from_config(
        cls,
        params: ModelParameters,
        cfg: _SpeedLoopConfig,
        torque_bounds_nm: tuple[float, float] | np.ndarray,
    ) -> SpeedLoop:
        """``cfg``: a baseline's section (``speed_gain_per_s``, ``accel_min/max_mps2``)."""
        return cls(
            params,
            cfg.speed_gain_per_s,
            cfg.accel_min_mps2,
            cfg.accel_max_mps2,
            (float(torque_bounds_nm[0]), float(torque_bounds_nm[1])),
        )

    def torque(self, speed_mps: float, speed_ref_mps: float) -> float:
        p = self.params
        accel = float(
            np.clip(
                self.gain_per_s * (speed_ref_mps - speed_mps),
                self.accel_min_mps2,
                self.accel_max_mps2,
            )
        )
        torque = p.wheel_radius_m * (p.mass_kg * accel + float(p.driving_resistance_n(speed_mps)))
        return float(np.clip(torque, *self.torque_bounds_nm))
