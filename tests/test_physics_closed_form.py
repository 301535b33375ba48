"""Closed-form checks of compute_power: each term alone where the others vanish, by construction."""
from __future__ import annotations

import dataclasses
import datetime as dt
import math

import numpy as np
import polars as pl
import pytest

from mobility import physics as ph
from mobility import resistance as res
from mobility.config import parse_mission
from mobility.errors import InputError
from mobility.schemas import POWER_1HZ
from mobility.vehicles import G_MPS2, load_vehicle

EQX = load_vehicle("equinox-2005")
M = EQX.mass_kg
RHO = 1.225


def cfg(**kw):
    d = {"vehicle": "equinox-2005", "atmosphere": {"air_density_kg_m3": RHO}}
    d.update(kw)
    return parse_mission(d)


def mr_straight_kn(ci=4137.0):
    """Σ R_i by hand for the Equinox: 4 equal tires, Eq. 2 and 4."""
    w = M * G_MPS2 / 1000 / 4
    nc = ci * 0.225 * 0.71 / (w * (1 - 0.017 / 0.125) ** 1.5 * (1 + 0.225 / 0.71) ** 0.75)
    return 4 * w * (12 / nc**2 + 0.007)


def test_output_schema(make_frames):
    out = ph.compute_power(make_frames([5.0, 5.0]), cfg())
    assert list(out.columns[: len(POWER_1HZ)]) == list(POWER_1HZ)
    assert [out.schema[c] for c in POWER_1HZ] == list(POWER_1HZ.values())
    for c in ("p_accessory_kw", "gamma", "soil", "mr_flag", "meas_reason"):
        assert c in out.columns


@pytest.mark.parametrize("step", ["thesis", "fastsim"])
def test_constant_speed_flat_is_mr_plus_drag(make_frames, step):
    v = 12.0
    out = ph.compute_power(make_frames(np.full(20, v)), cfg(step=step))
    drag = 0.5 * RHO * 0.42 * 2.686 * v**3 / 1000
    mr = mr_straight_kn() * v
    np.testing.assert_allclose(out["p_mr_kw"], mr, rtol=1e-12)
    np.testing.assert_allclose(out["p_drag_kw"], drag, rtol=1e-12)
    np.testing.assert_allclose(out["p_grade_kw"], 0.0, atol=1e-12)
    np.testing.assert_allclose(out["p_inertia_kw"], 0.0, atol=1e-12)
    np.testing.assert_allclose(out["p_mobility_kw"], mr + drag, rtol=1e-12)
    assert out["valid"].all()


@pytest.mark.parametrize("step", ["thesis", "fastsim"])
def test_constant_grade_adds_mgv_sin(make_frames, step):
    v, g = 8.0, 0.075
    sin = math.sin(math.atan(g))
    flat = ph.compute_power(make_frames(np.full(10, v)), cfg(step=step))
    up = ph.compute_power(make_frames(np.full(10, v), dhdt_mps=v * sin, grade=g), cfg(step=step))
    np.testing.assert_allclose(up["p_grade_kw"], M * G_MPS2 * v * sin / 1000, rtol=1e-12)
    np.testing.assert_allclose(up["p_mobility_kw"] - flat["p_mobility_kw"], M * G_MPS2 * v * sin / 1000,
                               rtol=1e-12)


def test_constant_acceleration_gives_m_1_gamma_a_v(make_frames):
    a = 0.8
    v = 2.0 + a * np.arange(15)
    out = ph.compute_power(make_frames(v, gear=3), cfg())
    gamma = EQX.gear(3).gamma  # Table 24: 0.100
    inner = slice(1, -1)  # the central difference is exact inside a linear ramp
    np.testing.assert_allclose(out["p_inertia_kw"].to_numpy()[inner], M * (1 + gamma) * a * v[inner] / 1000,
                               rtol=1e-12)
    assert (out["gamma"] == gamma).all()


def test_constant_acceleration_fastsim_step_is_kinetic_energy_difference(make_frames):
    a = 0.8
    v = 2.0 + a * np.arange(15)
    out = ph.compute_power(make_frames(v), cfg(step="fastsim"))
    ke = 0.5 * M * v**2 / 1000
    np.testing.assert_allclose(out["p_inertia_kw"].to_numpy()[1:], np.diff(ke), rtol=1e-12)
    assert out["p_inertia_kw"][0] == 0.0  # first second of a segment: v(t-1) = v(t)
    vbar = np.r_[v[0], 0.5 * (v[1:] + v[:-1])]
    np.testing.assert_allclose(out["p_drag_kw"], 0.5 * RHO * 0.42 * 2.686 * vbar**3 / 1000, rtol=1e-12)


def test_fastsim_step_does_not_cross_segments(make_frames):
    v = np.array([0.0, 2.0, 4.0, 10.0, 12.0])
    f = make_frames(v).with_columns(segment=pl.Series([0, 0, 0, 1, 1], dtype=pl.Int32))
    out = ph.compute_power(f, cfg(step="fastsim"))
    assert out["p_inertia_kw"][3] == 0.0  # new segment
    assert out["p_inertia_kw"][4] == pytest.approx(M * (144 - 100) / 2 / 1000)


def test_gamma_from_wheel_inertia_when_gear_unknown(make_frames):
    veh = {"base": "equinox-2005", "wheel_inertia_kg_m2": 0.9}
    c = parse_mission({"vehicle": veh})
    out = ph.compute_power(make_frames([5.0, 6.0, 7.0]), c)
    assert out["gamma"][0] == pytest.approx(4 * 0.9 / (M * 0.358**2))
    assert ph.compute_power(make_frames([5.0, 6.0, 7.0]), cfg())["gamma"][0] == 0.0  # no I_w: γ = 0


def test_ackermann_steer_angles():
    r = np.array([5.0, 20.0, np.inf, np.nan])
    ang = res.steer_angles_rad(r, EQX)
    assert list(ang) == [0]  # the front axle steers
    ai, ao = ang[0]
    wb, half = 2.858, 1.58 / 2
    assert ai[1] == pytest.approx(math.atan(wb / (20 - half)))
    assert ao[1] == pytest.approx(math.atan(wb / (20 + half)))
    assert ai[2] == ao[2] == ai[3] == 0.0
    # Ackermann: cot(outer) − cot(inner) = track / wheelbase
    assert 1 / math.tan(ao[1]) - 1 / math.tan(ai[1]) == pytest.approx(1.58 / wb)


def test_circle_of_5m_raises_mr_by_steered_wheel_numerics(make_frames):
    v, r = 2.3, 5.0
    straight = ph.compute_power(make_frames(np.full(5, v)), cfg())
    turn = ph.compute_power(make_frames(np.full(5, v), turn_radius_m=r), cfg())
    # by hand: rear tires as straight; front tires Nc_α = Nc(1 − 2.26 α^1.5) (Eq. 3), inner angle
    # atan(2.858/4.21) = 0.597 rad > 0.5 rad: clamped at ALPHA_MAX_RAD and flagged
    w = M * G_MPS2 / 1000 / 4
    nc = res.wheel_numeric_vti(4137, 0.225, 0.71, 0.125, 0.017, w)
    a_in = min(math.atan(2.858 / (r - 0.79)), res.ALPHA_MAX_RAD)
    a_out = math.atan(2.858 / (r + 0.79))
    expect = w * v * (2 * res.mr_ratio_vti_fine(nc) + res.mr_ratio_vti_fine(nc * (1 - 2.26 * a_in**1.5))
                      + res.mr_ratio_vti_fine(nc * (1 - 2.26 * a_out**1.5)))
    np.testing.assert_allclose(turn["p_mr_kw"], expect, rtol=1e-12)
    assert (turn["p_mr_kw"] > 1.5 * straight["p_mr_kw"]).all()
    assert (turn["mr_flag"] == "steer-clamped").all()
    assert turn["valid"].all()  # steer clamp keeps the second valid
    # a gentle 50 m curve raises MR a little, without flags
    gentle = ph.compute_power(make_frames(np.full(5, v), turn_radius_m=-50.0), cfg())
    assert (gentle["p_mr_kw"] > straight["p_mr_kw"]).all() and gentle["mr_flag"].null_count() == 5


def test_soft_soil_clamps_nc_and_flags_invalid(make_frames):
    out = ph.compute_power(make_frames([3.0, 3.0]), cfg(ci_kpa=100.0))  # Nc ≈ 3.1 < NC_MIN
    assert (out["mr_flag"] == "nc-clamped").all()
    assert not out["valid"].any()
    w = M * G_MPS2 / 1000 / 4
    assert out["p_mr_kw"][0] == pytest.approx(4 * w * 3.0 * res.mr_ratio_vti_fine(res.NC_MIN))
    assert np.isfinite(out["p_mr_kw"].to_numpy()).all()


def test_alternative_motion_resistance_models(make_frames):
    v = 10.0
    f = make_frames(np.full(3, v))
    w = M * G_MPS2 / 1000 / 4
    nc = res.wheel_numeric_vti(1500, 0.225, 0.71, 0.125, 0.017, w)
    cal = ph.compute_power(f, cfg(ci_kpa=1500, motion_resistance="vti-fine-calibrated"))
    assert cal["p_mr_kw"][0] == pytest.approx(4 * w * v * (5.07 / nc**1.71 + 0.011))  # Dettwiller 2018
    bn = (1500 * 0.225 * 0.71 / w) * (1 + 5 * 0.017 / 0.125) / (1 + 3 * 0.225 / 0.71)
    brix = ph.compute_power(f, cfg(ci_kpa=1500, motion_resistance="brixius"))
    assert brix["p_mr_kw"][0] == pytest.approx(4 * w * v * (1 / bn + 0.04))  # Brixius 1987
    crr = ph.compute_power(make_frames(np.full(3, v), grade=0.1, dhdt_mps=0.0),
                           cfg(motion_resistance="crr"))
    assert crr["p_mr_kw"][0] == pytest.approx(M * G_MPS2 * 0.00675 * math.cos(math.atan(0.1)) * v / 1000)


def test_crr_without_coefficient_is_an_input_error(make_frames):
    c = cfg(motion_resistance="crr")
    c = dataclasses.replace(c, vehicle=dataclasses.replace(c.vehicle, crr=None))
    with pytest.raises(InputError, match="crr"):
        ph.compute_power(make_frames([1.0]), c)


def test_coarse_soil_uses_brixius_with_flag(make_frames):
    f = make_frames(np.full(3, 4.0))
    coarse = ph.compute_power(f, cfg(soil="coarse", ci_kpa=1536))
    brix = ph.compute_power(f, cfg(motion_resistance="brixius", ci_kpa=1536))
    np.testing.assert_allclose(coarse["p_mr_kw"], brix["p_mr_kw"])
    assert (coarse["mr_flag"] == "coarse-brixius").all() and (coarse["soil"] == "coarse").all()
    assert coarse["valid"].all()


def test_drawbar_constant_and_per_second(make_frames):
    # Eq. 18, P = F·cos(Θ)·V with Θ the hitch force's angle to the vehicle axis (Sec. 3.8), not the
    # slope: on a 5 % grade with the load along the axis, P = F·V
    v, g, fn = 3.0, 0.05, 2000.0
    f = make_frames(np.full(3, v), grade=g, dhdt_mps=0.0)
    out = ph.compute_power(f, cfg(drawbar_n=fn))
    np.testing.assert_allclose(out["p_drawbar_kw"], fn * v / 1000)
    angled = ph.compute_power(f, cfg(drawbar_n=fn, drawbar_angle_deg=30.0))
    np.testing.assert_allclose(angled["p_drawbar_kw"], fn * math.cos(math.radians(30)) * v / 1000)
    f2 = f.with_columns(drawbar_n=pl.Series([500.0, None, 0.0]))
    out2 = ph.compute_power(f2, cfg(drawbar_n=fn))
    c = v / 1000
    np.testing.assert_allclose(out2["p_drawbar_kw"], [500 * c, fn * c, 0.0])
    np.testing.assert_allclose(out2["p_mobility_kw"] - out2["p_drawbar_kw"],
                               out["p_mobility_kw"] - out["p_drawbar_kw"])


def test_measured_power_only_clutch_engaged_brake_off(make_frames):
    f = make_frames(np.full(6, 9.0), gear=[2, 2, 2, 2, None, 2],
                    engine_speed_rpm=[1894.0, 1894, 1894, None, 1894, 1894],
                    engine_torque_nm=[88.64, 88.64, 88.64, 88.64, 88.64, 88.64],
                    clutch_engaged=[True, False, True, True, True, None],
                    brake_on=[False, False, True, False, False, False])
    out = ph.compute_power(f, cfg())
    pe = 2 * math.pi * 88.64 * 1894 / 60000
    pa = 0.0013 * 1894 + 0.3317
    assert out["p_drivewheel_kw"][0] == pytest.approx((pe - pa) * 0.91)
    assert out["meas_reason"].to_list() == [None, "clutch-disengaged", "brake-on", "no-can", None,
                                            "clutch-unknown"]
    assert out["p_drivewheel_kw"].is_null().to_list() == [False, True, True, True, False, True]
    # gear unknown: vehicle.drivetrain_efficiency
    assert out["p_drivewheel_kw"][4] == pytest.approx((pe - pa) * EQX.drivetrain_efficiency)
    assert out["p_engine_kw"][3] is None and out["p_engine_kw"][1] == pytest.approx(pe)


def test_no_can_gives_null_engine_power(make_frames):
    out = ph.compute_power(make_frames([5.0, 5.0]), cfg())
    assert out["p_engine_kw"].null_count() == 2 and out["p_drivewheel_kw"].null_count() == 2
    assert (out["meas_reason"] == "no-can").all()


def test_missing_inputs_give_null_terms_and_invalid(make_frames):
    f = make_frames([5.0, 5.0, 5.0], gps_ok=[True, False, True]).with_columns(
        speed_mps=pl.Series([5.0, 5.0, None]))
    out = ph.compute_power(f, cfg())
    assert out["valid"].to_list() == [True, False, False]
    assert out["p_mobility_kw"][2] is None


def test_empty_frames(make_frames):
    out = ph.compute_power(make_frames(np.zeros(0)), cfg())
    assert out.height == 0 and list(out.columns[: len(POWER_1HZ)]) == list(POWER_1HZ)


def test_fastsim_step_restarts_after_a_time_gap(make_frames):
    v = np.array([10.0, 10.0, 12.0, 12.0])
    f = make_frames(v)
    t = f["utc"].to_list()
    gap = t[:2] + [x + dt.timedelta(seconds=60) for x in t[2:]]  # 61 s between rows 1 and 2
    f = f.with_columns(utc=pl.Series(gap, dtype=pl.Datetime("us")))
    out = ph.compute_power(f, cfg(step="fastsim"))  # gap_split_s = 5 s (default)
    assert out["p_inertia_kw"].to_list() == [0.0, 0.0, 0.0, 0.0]
    no_gap = ph.compute_power(make_frames(v), cfg(step="fastsim"))
    assert no_gap["p_inertia_kw"][2] == pytest.approx(M * (144 - 100) / 2 / 1000)
