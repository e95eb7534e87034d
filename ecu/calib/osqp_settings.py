"""Schema of the OSQP settings of every QP of the ECU (MPC, ACC, path and speed planning): each
QP's ``osqp:`` section of the calibration (every key required; the YAML is the only source).

Fixed for reproducibility (DESIGN.md §8): a fixed adaptive-rho interval (OSQP's default rule
uses the wall clock), no time limit, warm starting on, no output.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from ecu.calib.loader import rng


@dataclass(frozen=True)
class OsqpSettings:
    """OSQP settings, fixed for determinism (DESIGN.md §8 pitfalls)."""

    eps_abs: float = field(metadata=rng(gt=0, lt=1))
    eps_rel: float = field(metadata=rng(ge=0, lt=1))
    max_iter: int = field(metadata=rng(ge=1))
    rho: float = field(metadata=rng(gt=0))
    sigma: float = field(metadata=rng(gt=0))
    alpha: float = field(metadata=rng(gt=0, lt=2))
    adaptive_rho: bool
    adaptive_rho_interval: int = field(metadata=rng(ge=1))
    """Iterations between rho updates; fixed (0 = OSQP's wall-clock rule, not reproducible)."""
    scaling: int = field(metadata=rng(ge=0, le=100))
    check_termination: int = field(metadata=rng(ge=1))
    check_dualgap: bool
    polishing: bool
    accept_max_iter_residual: float = field(metadata=rng(ge=0))
    """Iteration budget policy (not an OSQP setting): when ``max_iter`` is reached, the last
    iterate is used if its primal residual is at most this (problem units); 0 = never. With a
    warm start the next cycle continues converging, as real-time-iteration MPC does."""

    def as_kwargs(self) -> dict[str, Any]:
        """Keyword arguments for ``osqp.OSQP.setup`` (OSQP's default time limit, 1e10 s, is off)."""
        return {
            "eps_abs": self.eps_abs,
            "eps_rel": self.eps_rel,
            "max_iter": self.max_iter,
            "rho": self.rho,
            "sigma": self.sigma,
            "alpha": self.alpha,
            "adaptive_rho": int(self.adaptive_rho),
            "adaptive_rho_interval": self.adaptive_rho_interval,
            "scaling": self.scaling,
            "check_termination": self.check_termination,
            "check_dualgap": int(self.check_dualgap),
            "polishing": int(self.polishing),
            "warm_starting": 1,
            "verbose": 0,
        }
