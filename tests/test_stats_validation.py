"""Validation statistics (mobility.stats) against a hand-computed case and numpy/scipy."""
from __future__ import annotations

import datetime as dt
import math

import numpy as np
import polars as pl
import pytest
from scipy import stats as sps

from mobility.schemas import VALIDATION
from mobility.stats import segment_stats, validation

T0 = dt.datetime(2011, 12, 16, 15, 0, 0)


def make(pred, meas, *, gear=None, hdop=None, valid=None, clutch=None, brake=None):
    n = len(pred)
    utc = pl.Series([T0 + dt.timedelta(seconds=i) for i in range(n)], dtype=pl.Datetime("us"))
    power = pl.DataFrame({"utc": utc, "p_mobility_kw": pl.Series(pred, dtype=pl.Float64),
                          "p_drivewheel_kw": pl.Series(meas, dtype=pl.Float64),
                          "valid": pl.Series(valid or [True] * n, dtype=pl.Boolean)})
    frames = pl.DataFrame({"utc": utc,
                           "hdop": pl.Series(hdop or [1.0] * n, dtype=pl.Float64),
                           "gear": pl.Series(gear or [2] * n, dtype=pl.Int16),
                           "clutch_engaged": pl.Series(clutch or [True] * n, dtype=pl.Boolean),
                           "brake_on": pl.Series(brake or [False] * n, dtype=pl.Boolean)})
    return frames, power


def test_hand_computed_case():
    # pred 2, 4, 6; meas 1, 5, 4 → e = 1, -1, 2
    s = segment_stats(np.array([2.0, 4, 6]), np.array([1.0, 5, 4]), np.array([1.0, 2, 3]))
    assert s["n"] == 3
    assert s["avg_pred_kw"] == pytest.approx(4.0) and s["avg_meas_kw"] == pytest.approx(10 / 3)
    assert s["std_pred_kw"] == pytest.approx(2.0)
    assert s["std_meas_kw"] == pytest.approx(math.sqrt(13 / 3))
    assert s["rmse_kw"] == pytest.approx(math.sqrt(2))
    assert s["cv_rmse"] == pytest.approx(math.sqrt(2) / (10 / 3))
    assert s["aape"] == pytest.approx((1 + 0.2 + 0.5) / 3)  # |e|/|meas| = 1, 1/5, 2/4
    assert s["r2"] == pytest.approx(4 / 13)  # 1 - 6 / (26/3)
    assert s["slope_through_origin"] == pytest.approx(46 / 42)  # Σ pm / Σ m²
    assert s["corr_abs_err_hdop"] == pytest.approx(math.sqrt(3) / 2)


def test_against_numpy_scipy():
    rng = np.random.default_rng(7)
    meas = rng.normal(6.0, 8.0, 500)
    pred = 1.2 * meas + rng.normal(0, 3.0, 500)
    hdop = rng.uniform(0.8, 3.0, 500)
    s = segment_stats(pred, meas, hdop)
    assert s["std_pred_kw"] == pytest.approx(np.std(pred, ddof=1))
    assert s["rmse_kw"] == pytest.approx(np.sqrt(np.mean((pred - meas) ** 2)))
    k, *_ = np.linalg.lstsq(meas[:, None], pred, rcond=None)
    assert s["slope_through_origin"] == pytest.approx(k[0])
    assert s["corr_abs_err_hdop"] == pytest.approx(sps.pearsonr(np.abs(pred - meas), hdop).statistic)
    ss_res = np.sum((meas - pred) ** 2)
    assert s["r2"] == pytest.approx(1 - ss_res / (np.var(meas) * meas.size))
    assert s["aape"] == pytest.approx(np.mean(np.abs((pred - meas) / meas)))


def test_validation_segments_and_filters():
    pred = [2.0, 4.0, 6.0, -1.0, 3.0, 9.0, 5.0]
    meas = [1.0, 5.0, 4.0, -2.0, None, 8.0, 5.0]
    frames, power = make(pred, meas, gear=[2, 2, 2, 3, 3, 3, 3],
                         valid=[True, True, True, True, True, False, True],
                         brake=[False] * 6 + [True])
    v = validation(frames, power)
    assert v.columns[: len(VALIDATION)] == list(VALIDATION)
    assert v["segment"].to_list() == ["all", "positive", "gear_2", "gear_3"]
    n = dict(zip(v["segment"], v["n"]))
    # s4 has no measurement, s5 is invalid, s6 has the brake on
    assert n == {"all": 4, "positive": 3, "gear_2": 3, "gear_3": 1}
    g2 = v.filter(pl.col("segment") == "gear_2").row(0, named=True)
    assert g2["rmse_kw"] == pytest.approx(math.sqrt(2))
    assert v.filter(pl.col("segment") == "gear_3")["std_pred_kw"].item() is None  # n = 1: NULL, never NaN


def test_no_measured_power_gives_empty_frame():
    frames, power = make([1.0, 2.0], [None, None])
    out = validation(frames, power)
    assert out.height == 0 and out.columns[: len(VALIDATION)] == list(VALIDATION)
    assert validation(frames, power.drop("p_drivewheel_kw")).height == 0


def test_clutch_disengaged_seconds_are_not_compared():
    frames, power = make([1.0, 2.0, 3.0], [1.0, 2.0, 30.0], clutch=[True, True, False])
    row = validation(frames, power).row(0, named=True)
    assert row["n"] == 2 and row["rmse_kw"] == 0.0 and row["aape"] == 0.0


def test_error_of_average_positive_power_hand_computed():
    # pred 3, -1, 5, 2; meas 2, 1, -2, 4.  Positive pred: 3, 5, 2 → 10/3; positive meas: 2, 1, 4 → 7/3
    # |10/3 − 7/3| / (7/3) = 3/7 (Bozdech 2011, Ch. 6: error of the average positive power)
    s = segment_stats(np.array([3.0, -1, 5, 2]), np.array([2.0, 1, -2, 4]))
    assert s["avg_pos_pred_kw"] == pytest.approx(10 / 3)
    assert s["avg_pos_meas_kw"] == pytest.approx(7 / 3)
    assert s["ape_avg_positive"] == pytest.approx(3 / 7)
    assert s["share_pos_pred"] == pytest.approx(0.75) and s["share_pos_meas"] == pytest.approx(0.75)
