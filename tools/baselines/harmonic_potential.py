"""Harmonic (velocity) potential path planning on a road grid (paper ref. 50).

The paper compares against "the improved velocity harmonic potential method" (sec. 5.1, ref.
50), which "needs to build a hazard potential map". That reference is not at hand; this is the
textbook harmonic-function planner (Connolly, Burns & Weiss 1990) in its potential-flow form
(the fluid analogy of Feder & Slotine 1997: the path is a streamline of an ideal flow from the
start to the goal), written for a road:

1. Map. The path QP's free space (:class:`FreeSpace`: road band minus the obstacles grown by
   half the vehicle width and the margins) is rasterised conservatively on an (s, L) grid
   between the start and goal stations (a cell is free only if all of it is free).
2. Laplace's equation  α² ∂²φ/∂s² + ∂²φ/∂L² = 0  on the free cells (5-point finite volume,
   assembled vectorised, solved with scipy.sparse.linalg.spsolve): road edges and obstacles
   are walls (zero normal flux, i.e. Neumann: the flow cannot enter them), φ = 1 on the
   start cross-section (inflow) and φ = 0 on the goal cross-section (outflow). Only the free
   region connected to the start is solved.
3. Path: the streamline through the start, dp/dℓ = u/|u| with the flux u = -(α² ∂φ/∂s,
   ∂φ/∂L) (central differences, φ extended into the walls by its nearest free value,
   bilinear interpolation), integrated by RK4 with step ``streamline_step_m`` until the goal
   station. Harmonic functions have no local minima, so the streamline cannot stall before
   the goal (away from stagnation points); walls are streamlines, so it cannot cross them.

Why not the Dirichlet form (obstacles and edges φ = 1, goal φ = 0) of the textbook: in a road
200 m long and 5.75 m wide the harmonic function decays like exp(-π s / W), 1e-48 over the
test's 200 m, far below double precision: φ is exactly 1 at the start and has no gradient
(the known "flat region" problem), and Dirichlet road edges would also push the path to the
road's centre. The flow form has neither problem.

The improvement for road vehicles (our choice; the paper's variant is unknown): the
longitudinal stretch α (the equation is Laplace's in the coordinates (s/α, L)), which makes the
avoidance manoeuvre about α times longer than it is wide, as a road path must be; α = 1 gives
the isotropic textbook flow, whose streamlines turn around the obstacle within a few metres.

Limitations (of this form): the streamline keeps its share of the flow, so it ends at the goal
only when start and goal sit at the same relative position across the free road (true in
Test 1: both in the right-lane centre); a goal elsewhere would need a sink at the goal. What
the paper's variant may add: vehicle-speed-dependent potentials, moving obstacles, a smoother
(higher-order) interpolation of the field.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy import ndimage

from ecu.calib.loader import rng
from tools.baselines.common import (
    FreeSpace,
    OccupancyGrid,
    PlannedPath,
    PlanningScenario,
    endpoint_not_free,
    failed_path,
    rasterise,
)

__all__ = ["HarmonicField", "HarmonicPotentialConfig", "HarmonicPotentialPlanner", "solve_field"]


@dataclass(frozen=True)
class HarmonicPotentialConfig:
    """Parameters of :class:`HarmonicPotentialPlanner` (module docstring)."""

    cell_station_m: float = field(default=0.5, metadata=rng(gt=0, le=5))
    cell_offset_m: float = field(default=0.1, metadata=rng(gt=0, le=1))
    longitudinal_stretch: float = field(
        default=20.0, metadata=rng(ge=1, le=1000, doc="α; 1 = isotropic textbook flow")
    )
    streamline_step_m: float = field(default=0.25, metadata=rng(gt=0, le=5))
    max_path_length_factor: float = field(
        default=3.0, metadata=rng(gt=1, doc="give up after this many times the goal distance")
    )


@dataclass(frozen=True)
class HarmonicField:
    """The solved potential φ on the grid and the flux field u used for the streamline."""

    grid: OccupancyGrid
    phi: np.ndarray
    flux_s: np.ndarray
    flux_L: np.ndarray
    solved_cells: int


def solve_field(grid: OccupancyGrid, start_offset_m: float, stretch: float) -> HarmonicField | str:
    """Steps 2 of the module docstring; an error string if the problem is ill-posed."""
    free = grid.free
    ns, nl = free.shape
    j0 = int(np.clip(round((start_offset_m - grid.L_m[0]) / grid.dL_m), 0, nl - 1))
    if not free[0, j0]:
        return "start_cell_blocked"
    labels, _ = ndimage.label(free)
    region = labels == labels[0, j0]
    if not region[-1].any():
        return "goal_unreachable"
    fixed = np.zeros(free.shape, dtype=bool)
    fixed[0] = region[0]
    fixed[-1] = region[-1]
    value = np.zeros(free.shape)
    value[0] = 1.0
    unknown = region & ~fixed
    n = int(unknown.sum())
    index = np.full(free.shape, -1, dtype=np.int64)
    index[unknown] = np.arange(n)
    c_s = (stretch / grid.ds_m) ** 2
    c_L = 1.0 / grid.dL_m**2
    diag = np.zeros(free.shape)
    rhs = np.zeros(free.shape)
    rows, cols, vals = [], [], []
    for axis, c in ((0, c_s), (1, c_L)):
        a = [slice(None), slice(None)]
        b = [slice(None), slice(None)]
        a[axis], b[axis] = slice(None, -1), slice(1, None)
        ta, tb = tuple(a), tuple(b)
        link = region[ta] & region[tb]  # faces between two cells of the solved region
        for this, other in ((ta, tb), (tb, ta)):
            on = link & unknown[this]
            d = np.zeros(free.shape)
            d[this] = np.where(on, c, 0.0)
            diag += d
            both = on & unknown[other]
            rows.append(index[this][both])
            cols.append(index[other][both])
            vals.append(np.full(int(both.sum()), -c))
            bnd = on & fixed[other]
            r = np.zeros(free.shape)
            r[this] = np.where(bnd, c * value[other], 0.0)
            rhs += r
    A = sp.coo_matrix(
        (
            np.concatenate(vals + [diag[unknown]]),
            (np.concatenate(rows + [np.arange(n)]), np.concatenate(cols + [np.arange(n)])),
        ),
        shape=(n, n),
    ).tocsc()
    phi_u = spla.spsolve(A, rhs[unknown])
    if not np.all(np.isfinite(phi_u)):
        return "laplace_solve_failed"
    phi = np.where(fixed, value, 0.0)
    phi[unknown] = phi_u
    # extend φ into walls (nearest value in the region): zero normal gradient at the walls
    _, (ii, jj) = ndimage.distance_transform_edt(
        ~region, sampling=(grid.ds_m, grid.dL_m), return_indices=True
    )
    ext = phi[ii, jj]
    g_s, g_L = np.gradient(ext, grid.ds_m, grid.dL_m)
    return HarmonicField(grid, phi, -(stretch**2) * g_s, -g_L, n)


class HarmonicPotentialPlanner:
    """Streamline of a harmonic potential flow along the road (module docstring)."""

    method = "harmonic_potential"

    def __init__(self, config: HarmonicPotentialConfig | None = None) -> None:
        self.config = config or HarmonicPotentialConfig()

    def plan(self, sc: PlanningScenario, seed: int = 0) -> PlannedPath:
        """Build the map, solve Laplace, follow the streamline (``seed`` unused)."""
        del seed  # deterministic method; same signature as the other planners
        cfg = self.config
        fs = FreeSpace.from_scenario(sc)
        if (blocked := endpoint_not_free(sc, fs)) is not None:
            return _failed(blocked)
        grid = rasterise(
            fs, sc.start_station_m, sc.goal_station_m, cfg.cell_station_m, cfg.cell_offset_m
        )
        fld = solve_field(grid, sc.start_offset_m, cfg.longitudinal_stretch)
        if isinstance(fld, str):
            return _failed(fld)
        s, L, status, steps = self._streamline(fld, sc)
        return PlannedPath(
            method=self.method,
            station_m=s,
            offset_m=L,
            success=status == "ok",
            status=status,
            iterations=steps,
            diagnostics={"cells": int(fld.solved_cells)},
        )

    def _streamline(
        self, fld: HarmonicField, sc: PlanningScenario
    ) -> tuple[np.ndarray, np.ndarray, str, int]:
        """Step 3: RK4 on the unit flux direction, bilinear interpolation (scalar loop)."""
        cfg = self.config
        g = fld.grid
        s0g, l0g, ds, dL = float(g.s_m[0]), float(g.L_m[0]), g.ds_m, g.dL_m
        ns, nl = fld.flux_s.shape
        us, ul = fld.flux_s, fld.flux_L

        def direction(s: float, L: float) -> tuple[float, float]:
            fi = (s - s0g) / ds
            fj = (L - l0g) / dL
            i = min(max(int(fi), 0), ns - 2)
            j = min(max(int(fj), 0), nl - 2)
            a = min(max(fi - i, 0.0), 1.0)
            b = min(max(fj - j, 0.0), 1.0)
            w00, w10, w01, w11 = (1 - a) * (1 - b), a * (1 - b), (1 - a) * b, a * b
            vs = w00 * us[i, j] + w10 * us[i + 1, j] + w01 * us[i, j + 1] + w11 * us[i + 1, j + 1]
            vl = w00 * ul[i, j] + w10 * ul[i + 1, j] + w01 * ul[i, j + 1] + w11 * ul[i + 1, j + 1]
            norm = math.hypot(vs, vl)
            if not norm > 1e-12:
                return math.nan, math.nan
            return vs / norm, vl / norm

        h = cfg.streamline_step_m
        sg = sc.goal_station_m
        s, L = sc.start_station_m, sc.start_offset_m
        out_s, out_L = [s], [L]
        max_steps = int(math.ceil(cfg.max_path_length_factor * sc.length_m / h))
        for step in range(1, max_steps + 1):
            k1 = direction(s, L)
            k2 = direction(s + 0.5 * h * k1[0], L + 0.5 * h * k1[1])
            k3 = direction(s + 0.5 * h * k2[0], L + 0.5 * h * k2[1])
            k4 = direction(s + h * k3[0], L + h * k3[1])
            s_new = s + h / 6.0 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
            L_new = L + h / 6.0 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
            if not (math.isfinite(s_new) and math.isfinite(L_new)):
                return np.array(out_s), np.array(out_L), "stagnation", step
            if s_new >= sg:  # cut the last step at the goal station
                w = (sg - s) / (s_new - s)
                out_s.append(sg)
                out_L.append(L + w * (L_new - L))
                return np.array(out_s), np.array(out_L), "ok", step
            s, L = s_new, L_new
            out_s.append(s)
            out_L.append(L)
        return np.array(out_s), np.array(out_L), "too_long", max_steps


def _failed(status: str) -> PlannedPath:
    return failed_path(HarmonicPotentialPlanner.method, status)
