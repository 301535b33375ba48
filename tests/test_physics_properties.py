"""Property tests (hypothesis) of compute_power."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mobility import physics as ph
from mobility.config import parse_mission
from mobility.vehicles import G_MPS2

speeds = st.lists(st.floats(0.0, 35.0), min_size=3, max_size=40)
heights = st.lists(st.floats(-30.0, 30.0), min_size=1, max_size=30)


def cfg(mass=None, **kw):
    veh = {"base": "equinox-2005"} if mass is None else {"base": "equinox-2005", "mass_kg": mass}
    return parse_mission({"vehicle": veh, **kw})


@pytest.fixture(scope="module")
def route_frames(make_frames):
    def build(v, h):
        """Frames of a route with elevation h (m) per second; dh/dt by central difference."""
        h = np.asarray(h, float)
        dhdt = np.gradient(h) if len(h) > 1 else np.zeros(1)
        with np.errstate(divide="ignore", invalid="ignore"):
            grade = np.where(np.asarray(v) > 0, dhdt / np.maximum(v, 1e-9), 0.0)
        return make_frames(v, dhdt_mps=dhdt, grade=np.clip(grade, -1, 1))

    return build


@settings(max_examples=30, deadline=None)
@given(v=speeds, k=st.floats(0.2, 10.0), step=st.sampled_from(["thesis", "fastsim"]),
       mr=st.sampled_from(["crr", "vti-fine"]))
def test_power_scales_with_mass_where_it_should(route_frames, v, k, step, mr):
    h = np.linspace(0, 3.0, len(v))
    f = route_frames(v, h)
    m0 = 2000.0
    a = ph.compute_power(f, cfg(m0, step=step, motion_resistance=mr))
    b = ph.compute_power(f, cfg(m0 * k, step=step, motion_resistance=mr))
    for c in ("p_grade_kw", "p_inertia_kw"):  # Eq. 9, 13: proportional to m
        np.testing.assert_allclose(b[c].to_numpy(), k * a[c].to_numpy(), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(b["p_drag_kw"].to_numpy(), a["p_drag_kw"].to_numpy(), rtol=1e-12)  # Eq. 15
    if mr == "crr":  # m·g·Crr·V: proportional
        np.testing.assert_allclose(b["p_mr_kw"].to_numpy(), k * a["p_mr_kw"].to_numpy(), rtol=1e-9, atol=1e-12)
    else:  # VTI: R = W·(12/Nc² + 0.007) with Nc ∝ 1/W grows faster than m (heavier tires sink more)
        pa, pb = a["p_mr_kw"].to_numpy(), b["p_mr_kw"].to_numpy()
        if k >= 1:
            assert (pb >= k * pa * (1 - 1e-12)).all()
        else:
            assert (pb <= k * pa * (1 + 1e-12)).all()


@settings(max_examples=30, deadline=None)
@given(h=heights, v=st.floats(1.0, 30.0))
def test_reversing_route_swaps_grade_energy_sign(route_frames, h, v):
    h = np.r_[0.0, 0.0, h, 5.0, 5.0]  # level ends: the central-difference sum telescopes
    n = len(h)
    fwd = ph.compute_power(route_frames(np.full(n, v), h), cfg())
    rev = ph.compute_power(route_frames(np.full(n, v), h[::-1]), cfg())
    e_f, e_r = fwd["p_grade_kw"].sum(), rev["p_grade_kw"].sum()
    np.testing.assert_allclose(e_f, -e_r, atol=1e-9)
    # and each equals m·g·Δh of the route (the central-difference sum, one-sided at the ends,
    # telescopes to h[-1] − h[0])
    m = cfg().vehicle.mass_kg
    np.testing.assert_allclose(e_f, m * G_MPS2 * (h[-1] - h[0]) / 1000, atol=1e-9)


@settings(max_examples=30, deadline=None)
@given(h=heights, v=st.floats(0.5, 30.0), mr=st.sampled_from(["crr", "vti-fine", "brixius"]))
def test_hill_loop_never_costs_less_than_flat(route_frames, h, v, mr):
    hill = np.r_[0.0, 0.0, np.abs(h), 0.0, 0.0]  # up, then back down to the start height
    n = len(hill)
    flat = ph.compute_power(route_frames(np.full(n, v), np.zeros(n)), cfg(motion_resistance=mr))
    loop = ph.compute_power(route_frames(np.full(n, v), hill), cfg(motion_resistance=mr))
    pf, pl_ = flat["p_mobility_kw"].to_numpy(), loop["p_mobility_kw"].to_numpy()
    # crr carries FASTSim's cos Θ (normal load on a slope): the loop may save exactly that much
    cos_saving = (flat["p_mr_kw"] - loop["p_mr_kw"]).sum() if mr == "crr" else 0.0
    assert cos_saving >= 0
    assert pl_.clip(0).sum() >= pf.clip(0).sum() - cos_saving - 1e-9  # positive (delivered) energy
    np.testing.assert_allclose(pl_.sum(), pf.sum() - cos_saving, rtol=1e-9, atol=1e-9)  # net: grade nets out
