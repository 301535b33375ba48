"""Parity with NREL FASTSim 2.1.5's road-load equations (2012 Ford Fusion, UDDS / HWFET / US06).

The reference ``tests/data/fastsim/fusion_2012_reference.csv`` was written once by
``tests/data/fastsim/make_reference.py`` running FASTSim 2.1.5 itself (``RustSimDrive``, PyPI
``fastsim==2.1.5``); these tests read the file and never import FASTSim. The speed fed to our
model is FASTSim's achieved speed ``mps_ach`` (equal to the cycle on UDDS and HWFET; on US06 the
Fusion misses the trace by up to 0.87 m/s, and FASTSim's powers belong to the achieved speed).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import polars as pl
import pytest

from mobility import physics as ph
from mobility.config import parse_mission
from mobility.vehicles import load_vehicle

DATA = Path(__file__).parent / "data"
REF = pl.read_csv(DATA / "fastsim" / "fusion_2012_reference.csv")
PARAMS = dict(pl.read_csv(DATA / "fastsim" / "fusion_2012_params.csv").iter_rows())
CYCLES = ["udds", "hwfet", "us06"]


def cfg(step):
    return parse_mission({"vehicle": "ford-fusion-2012", "motion_resistance": "crr", "step": step,
                          "atmosphere": {"air_density_kg_m3": 1.2}})  # FASTSim: 1.2 kg/m³


def ref(cycle):
    return REF.filter(pl.col("cycle") == cycle)


@pytest.fixture(scope="module")
def frames_for(make_frames):
    """frames_for(cycle): frames_1hz of FASTSim's achieved speed on the cycle, with its grade."""
    return lambda cycle: _frames_for(make_frames, cycle)


def _frames_for(make_frames, cycle):
    r = ref(cycle)
    cyc = pl.read_csv(DATA / "fastsim-cycles" / f"{cycle}.csv")
    assert cyc["cycSecs"].to_list() == r["time_s"].to_list()
    np.testing.assert_array_equal(cyc["cycMps"].to_numpy(), r["cyc_mps"].to_numpy())
    v = r["mps_ach"].to_numpy()
    grade = cyc["cycGrade"].to_numpy().astype(float)
    return make_frames(v, grade=grade, dhdt_mps=v * np.sin(np.arctan(grade)))


def test_vehicle_matches_fastsim_database():
    v = load_vehicle("ford-fusion-2012")
    assert v.mass_kg == float(PARAMS["veh_kg"])
    assert v.drag_coefficient == float(PARAMS["drag_coef"])
    assert v.frontal_area_m2 == float(PARAMS["frontal_area_m2"])
    assert v.crr == float(PARAMS["wheel_rr_coef"])
    assert v.rolling_radius_m == float(PARAMS["wheel_radius_m"])
    assert v.wheel_inertia_kg_m2 == float(PARAMS["wheel_inertia_kg_m2"])
    assert v.n_wheels == float(PARAMS["num_wheels"])


@pytest.mark.parametrize("cycle", CYCLES)
def test_fastsim_step_per_second_parity(frames_for, cycle):
    out = ph.compute_power(frames_for(cycle), cfg("fastsim"))
    r = ref(cycle)
    pairs = {"p_drag_kw": "drag_kw", "p_mr_kw": "rr_kw", "p_grade_kw": "ascent_kw"}
    for ours, theirs in pairs.items():
        np.testing.assert_allclose(out[ours].to_numpy(), r[theirs].to_numpy(), rtol=0, atol=1e-6,
                                   err_msg=f"{cycle}: {ours} vs FASTSim {theirs}")
    # our inertia term = FASTSim's accel_kw + cyc_tire_inertia_kw (γ = N·I_w/(m·r²))
    np.testing.assert_allclose(out["p_inertia_kw"].to_numpy(),
                               (r["accel_kw"] + r["cyc_tire_inertia_kw"]).to_numpy(), rtol=0, atol=1e-6)
    np.testing.assert_allclose(out["p_mobility_kw"].to_numpy(), r["cyc_whl_kw_req"].to_numpy(),
                               rtol=0, atol=1e-6, err_msg=f"{cycle}: wheel power")


@pytest.mark.parametrize("cycle", CYCLES)
def test_thesis_convention_energy_agrees(frames_for, cycle):
    out = ph.compute_power(frames_for(cycle), cfg("thesis"))
    p = out["p_mobility_kw"].to_numpy()
    q = ref(cycle)["cyc_whl_kw_req"].to_numpy()
    e_pos, f_pos = p.clip(0).sum(), q.clip(0).sum()
    assert e_pos == pytest.approx(f_pos, rel=0.02), (cycle, e_pos / f_pos)
    assert p.sum() == pytest.approx(q.sum(), rel=1e-3), (cycle, p.sum() / q.sum())
