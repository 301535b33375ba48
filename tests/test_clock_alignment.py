"""mobility.clock.align: the CAN clock and GPS lag decision of a mission, as a typed Alignment
record (closed-form synthetic speeds: a known lag and a known logger clock must come back)."""
from __future__ import annotations

import json

import numpy as np
import pytest

from mobility.clock import ALIGNMENT_COLUMNS, Alignment, CanTiming, GpsSpeeds, align

OFF = 1.3e9  # UTC epoch s of logger time 0


def speed(t):
    """A smooth, varying true speed (m/s): 8 ± 4 m/s, 40 s period."""
    return 8.0 + 4.0 * np.sin(2 * np.pi * np.asarray(t) / 40.0)


def gps(sog_lag_s=None, pos_lag_s=0.0, n=600, gps_lag_s=None):
    """1 Hz GPS speeds: SOG late by sog_lag_s (None: no SOG), positions late by pos_lag_s."""
    t = OFF + np.arange(n, dtype=float)
    v_pos = speed(t - OFF - pos_lag_s)
    sog = np.full(n, np.nan) if sog_lag_s is None else speed(t - OFF - sog_lag_s)
    used = np.where(np.isfinite(sog), sog, v_pos)
    return GpsSpeeds(t, used, sog, v_pos, np.ones(n, dtype=bool))


def can(drift=1.0, n_s=600.0, rate_hz=10.0):
    """CAN speed on the logger clock t_utc = OFF + t_log / drift."""
    t_log = np.arange(0.0, n_s * drift, drift / rate_hz)
    return CanTiming(t_log, speed(t_log / drift), "wheel_speed_mps", float(np.median(t_log)))


def test_configured_lag_without_can():
    a = align(gps(sog_lag_s=1.0), None, gps_lag_s=1.5, gps_lag_source="config")
    assert (a.gps_lag_s, a.gps_lag_method, a.gps_lag_note) == (1.5, "config", None)
    assert a.clock_method == "none" and a.can_clock_offset_s is None and not a.can_aligned


def test_auto_lag_from_positions_without_can():
    # SOG late by 1.0 s against positions: v_sog(t + 1.0) = v_pos(t)
    a = align(gps(sog_lag_s=1.0), None, gps_lag_s=2.0, gps_lag_source="auto")
    assert a.gps_lag_method == "auto-positions"
    assert a.gps_lag_s == pytest.approx(1.0, abs=0.05)
    assert a.gps_lag_stderr_s < 0.1 and "no CAN speed" in a.gps_lag_note


def test_auto_lag_without_sog_nor_can_is_the_fallback_and_says_so():
    a = align(gps(sog_lag_s=None), None, gps_lag_s=2.0, gps_lag_source="auto")
    assert (a.gps_lag_s, a.gps_lag_method) == (2.0, "default")
    assert "needs CAN speed" in a.gps_lag_note and a.gps_lag_stderr_s is None


def test_configured_clock_and_auto_lag_against_can_speed():
    # GPS speed late by 1.2 s; the logger clock given (offset, drift): the lag is measured against CAN
    a = align(gps(sog_lag_s=1.2, pos_lag_s=1.2), can(drift=0.996994), gps_lag_s=2.0, gps_lag_source="auto",
              clock_offset_s=OFF, clock_drift=0.996994)
    assert (a.clock_method, a.can_clock_offset_s, a.can_clock_drift) == ("config", OFF, 0.996994)
    assert a.can_aligned and a.can_speed_input == "wheel_speed_mps"
    assert a.gps_lag_method == "auto" and a.gps_lag_s == pytest.approx(1.2, abs=0.05)


def test_speed_correlation_clock_subtracts_the_lag():
    # no clock given: CAN-vs-GPS correlation sees offset + lag = OFF + 1.5; with the configured
    # 1.5 s lag the logger's true offset is OFF
    a = align(gps(sog_lag_s=1.5, pos_lag_s=1.5), can(), gps_lag_s=1.5, gps_lag_source="config")
    assert a.clock_method.startswith("xcorr") and a.gps_lag_method == "config"
    assert a.can_clock_offset_s == pytest.approx(OFF, abs=0.1)
    assert a.clock_details["offset_vs_gps_speed_s"] == pytest.approx(OFF + 1.5, abs=0.1)
    assert "windows" not in a.clock_details


def test_can_without_any_clock_is_not_aligned():
    timing = CanTiming(None, None, None, median_t_log_s=12.0)  # no speed, no pairs, no header
    a = align(gps(sog_lag_s=1.0), timing, gps_lag_s=2.0, gps_lag_source="default")
    assert not a.can_aligned and a.can_note.startswith("CAN could not be aligned to UTC")


def test_unknown_lag_source_is_an_error():
    with pytest.raises(ValueError, match="gps_lag_source"):
        align(gps(), None, gps_lag_s=2.0, gps_lag_source="guess")


def test_alignment_as_dict_row_and_back():
    a = align(gps(sog_lag_s=1.5, pos_lag_s=1.5), can(), gps_lag_s=1.5, gps_lag_source="config")
    d = a.as_dict()
    json.dumps(d)  # plain values only
    assert list(d)[:2] == ["gps_lag_s", "gps_lag_method"]  # no notes: not in the dict
    row = a.to_row()
    assert row.height == 1 and dict(row.schema) == ALIGNMENT_COLUMNS
    assert Alignment.from_dict(d) == a
    assert Alignment.from_dict(row.row(0, named=True)) == a
    assert Alignment.from_dict({**d, "n_seconds": 600, "utm_epsg": 32617}) == a  # an info dict
