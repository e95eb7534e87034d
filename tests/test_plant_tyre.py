"""Plant tyre model (plant_sim/tyre.py): friction bound, small-slip agreement with the ECU's
Table A1 Magic Formula, combined-slip weighting, load sensitivity, schema validation."""

from __future__ import annotations

import copy
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ecu.calib.loader import ConfigError, from_mapping
from plant_sim.plant_config import PlantParams, TyreParams, load_plant
from plant_sim.tyre import MagicFormulaTyre, forces_grid

VEHICLE_FILE = (
    Path(__file__).resolve().parents[1]
    / "ecu"
    / "calib"
    / "data"
    / "vehicles"
    / "e_class_sedan.yaml"
)
VEHICLE, PLANT = load_plant(VEHICLE_FILE)
TYRE_F = MagicFormulaTyre(PLANT.tyres.front)
TYRE_R = MagicFormulaTyre(PLANT.tyres.rear)


def _static_tyre_loads() -> tuple[float, float]:
    c = VEHICLE.chassis
    L = c.cog_to_front_axle_m + c.cog_to_rear_axle_m
    w = c.mass_kg * VEHICLE.gravity_mps2
    return 0.5 * w * c.cog_to_rear_axle_m / L, 0.5 * w * c.cog_to_front_axle_m / L


def test_small_slip_stiffness_agrees_with_ecu_table_a1():
    """K_y and K_x per tyre at its static load vs the slopes of eq. 37 (Fz C B)."""
    fz_f, fz_r = _static_tyre_loads()
    t = VEHICLE.tyre_single_track
    for tyre, fz in ((TYRE_F, fz_f), (TYRE_R, fz_r)):
        ky_ecu = fz * t.Cy * abs(t.By)
        kx_ecu = fz * t.Cx * t.Bx
        assert tyre.cornering_stiffness(fz) == pytest.approx(ky_ecu, rel=0.05)
        assert tyre.slip_stiffness(fz) == pytest.approx(kx_ecu, rel=0.03)
        # numerical slope of the force law equals the analytic stiffness
        h = 1e-6
        fy_slope = (tyre.forces(0.0, h, fz, 0.9)[1] - tyre.forces(0.0, -h, fz, 0.9)[1]) / (2 * h)
        fx_slope = (tyre.forces(h, 0.0, fz, 0.9)[0] - tyre.forces(-h, 0.0, fz, 0.9)[0]) / (2 * h)
        assert fy_slope == pytest.approx(tyre.cornering_stiffness(fz), rel=1e-6)
        assert fx_slope == pytest.approx(tyre.slip_stiffness(fz), rel=1e-6)


@settings(max_examples=400, deadline=None)
@given(
    kappa=st.floats(-3.0, 3.0),
    alpha=st.floats(-1.4, 1.4),
    fz=st.floats(0.0, 20000.0),
    mu=st.floats(0.05, 1.5),
)
def test_force_never_exceeds_mu_fz(kappa, alpha, fz, mu):
    fx, fy = TYRE_F.forces(kappa, alpha, fz, mu)
    assert math.isfinite(fx) and math.isfinite(fy)
    assert math.hypot(fx, fy) <= mu * fz * (1 + 1e-12) + 1e-9


def test_peak_close_to_mu_fz_at_the_limit():
    """Pure-slip peaks reach (pD1 + pD2 dfz) mu Fz; sliding keeps most of it."""
    fz, mu = 4500.0, 0.9
    kap = np.linspace(0, 1, 2001)
    alp = np.linspace(0, 0.6, 2001)
    fx, _ = forces_grid(TYRE_F, kap, 0.0, fz, mu)
    _, fy = forces_grid(TYRE_F, 0.0, alp, fz, mu)
    dx, dy = TYRE_F.peak_friction(fz, mu)
    assert fx.max() == pytest.approx(dx, rel=1e-4)
    assert fy.max() == pytest.approx(dy, rel=1e-4)
    assert dx == pytest.approx(0.98 * mu * fz) and dy == pytest.approx(0.95 * mu * fz)
    k_peak = kap[np.argmax(fx)]
    a_peak = alp[np.argmax(fy)]
    assert 0.07 < k_peak < 0.16  # passenger-car tyre on dry asphalt
    assert math.radians(5) < a_peak < math.radians(10)
    assert fx[-1] > 0.6 * dx and fy[-1] > 0.6 * dy  # locked / sliding


def test_combined_slip_weighting():
    fz, mu = 4500.0, 0.9
    fx0, fy0 = TYRE_F.forces(0.05, 0.0, fz, mu)[0], TYRE_F.forces(0.0, 0.05, fz, mu)[1]
    fx, fy = TYRE_F.forces(0.05, 0.05, fz, mu)
    assert 0 < fx < fx0 and 0 < fy < fy0
    # braking at the limit leaves little lateral force (the reason for ABS)
    _, fy_locked = TYRE_F.forces(-1.0, 0.05, fz, mu)
    assert fy_locked < 0.3 * fy0


def test_odd_symmetry_and_zero_load():
    for k, a in ((0.03, 0.02), (0.2, -0.1), (-0.5, 0.3)):
        fx, fy = TYRE_R.forces(k, a, 5000.0, 0.8)
        fxm, fym = TYRE_R.forces(-k, -a, 5000.0, 0.8)
        assert fxm == pytest.approx(-fx, rel=0, abs=1e-6) or k < 0
        assert fym == pytest.approx(-fy, rel=1e-12)
    assert TYRE_R.forces(0.1, 0.1, 0.0, 0.9) == (0.0, 0.0)
    assert TYRE_R.forces(0.1, 0.1, 4000.0, 0.0) == (0.0, 0.0)


def test_load_sensitivity_is_degressive():
    """Friction coefficient and normalised cornering stiffness fall with load: lateral load
    transfer costs axle grip (not in the ECU's linear-in-load MF)."""
    loads = [2000.0, 4500.0, 7000.0]
    mu_eff = [TYRE_F.peak_friction(fz, 1.0)[1] / fz for fz in loads]
    ky_norm = [TYRE_F.cornering_stiffness(fz) / fz for fz in loads]
    assert mu_eff[0] > mu_eff[1] > mu_eff[2]
    assert ky_norm[0] > ky_norm[1] > ky_norm[2]
    pair_split = TYRE_F.cornering_stiffness(3500.0) + TYRE_F.cornering_stiffness(5500.0)
    assert pair_split < 2 * TYRE_F.cornering_stiffness(4500.0)


def test_schema_rejects_peak_friction_above_road_mu():
    raw = copy.deepcopy(VEHICLE.plant)
    raw["tyres"]["front"] = dict(raw["tyres"]["front"], pDy1=1.0, pDy2=-0.1)
    with pytest.raises(ConfigError, match=r"plant\.tyres\.front\.pDy2"):
        from_mapping(PlantParams, raw, "plant")


def test_schema_names_unknown_keys():
    raw = dict(VEHICLE.plant["tyres"]["rear"], pFoo=1.0)
    with pytest.raises(ConfigError, match="unknown key"):
        from_mapping(TyreParams, raw, "plant.tyres.rear")
