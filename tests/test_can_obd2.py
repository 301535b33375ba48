"""OBD-II mode 01 decoding without a DBC, on real CANedge car logs (CSS Electronics)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import polars as pl
import pytest

from mobility.can import decode, load_dbcs, model_inputs, read_frames
from mobility.can.formats import FRAMES

CSS = Path(__file__).parent / "data" / "css-electronics"
CAR_2024 = CSS / "7512BE4D_00000427_00000001.MF4"
CAR_2021 = CSS / "3BA199E2_00000164_00000002-60FE415D.MF4"


@pytest.fixture(scope="module")
def car24():
    fr = read_frames(CAR_2024).frames
    return fr, decode(fr, [])


def _sig(res, name):
    return res.signals.filter((pl.col("message") == "OBD2") & (pl.col("signal") == name))


def test_reference_torque_pid_63_is_250_nm(car24):
    _fr, res = car24
    ref = _sig(res, "EngineReferenceTorque")["value"]
    assert ref.len() == 273  # README: 273 responses per PID
    assert ref.unique().to_list() == [250.0]


def test_formulas_against_hand_computed_bytes(car24):
    fr, res = car24
    resp = fr.filter(pl.col("frame_id") == 0x7E8)
    b = np.array([list(d) for d in resp["data"]], dtype=np.int64)
    for pid, name, f in [(0x0C, "EngineSpeed", lambda a, bb: (256 * a + bb) / 4),
                         (0x0D, "VehicleSpeed", lambda a, bb: a),
                         (0x62, "ActualEngineTorque", lambda a, bb: a - 125),
                         (0x04, "EngineLoad", lambda a, bb: a * 100 / 255),
                         (0x5E, "FuelRate", lambda a, bb: (256 * a + bb) / 20),
                         (0x11, "ThrottlePosition", lambda a, bb: a * 100 / 255)]:
        rows = b[(b[:, 1] == 0x41) & (b[:, 2] == pid)]
        exp = f(rows[:, 3], rows[:, 4]).astype(float)
        got = _sig(res, name).sort("t_log_s")["value"].to_numpy()
        assert len(got) == 273, name
        np.testing.assert_allclose(got, exp, rtol=1e-12)
    # README: OBD speed up to 86 km/h
    assert _sig(res, "VehicleSpeed")["value"].max() == 86.0


def test_torque_percent_times_pid_63(car24):
    _fr, res = car24
    mi = model_inputs(res.signals, {"engine_torque": "OBD2.ActualEngineTorque"}, [])
    pct = _sig(res, "ActualEngineTorque").sort("t_log_s")["value"].to_numpy()
    nm = mi.filter(pl.col("input") == "engine_torque_nm")["value"].to_numpy()
    np.testing.assert_allclose(nm, pct / 100 * 250)
    np.testing.assert_allclose(mi.filter(pl.col("input") == "engine_torque_pct")["value"].to_numpy(), pct)


def test_obd_speed_agrees_with_gnss_speed():
    # README: max speed 88 km/h (OBD) / 87 km/h (GNSS) in the 2021 split
    dbs = load_dbcs([CSS / "canmod-gps.dbc"])
    res = decode(read_frames(CAR_2021).frames, dbs)
    obd = _sig(res, "VehicleSpeed")["value"]
    gnss = res.signals.filter((pl.col("message") == "gnss_speed") & (pl.col("signal") == "Speed"))["value"] * 3.6
    assert obd.max() == 88.0
    assert gnss.max() == pytest.approx(87.0, abs=0.5)
    assert _sig(res, "EngineReferenceTorque").height == 0  # README: no PID 0x63 in this car's log


def test_non_mode01_and_short_responses_not_decoded():
    rows = [(0.0, "1", 0x7E8, False, False, 8, bytes([0x03, 0x7F, 0x01, 0x12, 0, 0, 0, 0]), 1),   # negative response
            (0.1, "1", 0x7E8, False, False, 8, bytes([0x10, 0x14, 0x49, 0x02, 1, 2, 3, 4]), 2),   # ISO-TP first frame
            (0.2, "1", 0x7E8, False, False, 8, bytes([0x02, 0x41, 0x0C, 0, 0, 0, 0, 0]), 3),      # rpm without B: too short
            (0.3, "1", 0x7E9, False, False, 8, bytes([0x04, 0x41, 0x0C, 0x1A, 0xF8, 0, 0, 0]), 4)]  # 1726 rpm
    res = decode(pl.DataFrame(rows, schema=FRAMES, orient="row"), [])
    assert res.signals["signal"].to_list() == ["EngineSpeed"]
    assert res.signals["value"].to_list() == [(0x1A * 256 + 0xF8) / 4]
    assert res.stats["obd2_other"] == 3


def test_gear_pid_a4_is_plausible(car24):
    # PID 0xA4 gear = B >> 4 (SAE J1979-DA); check against physics: engine rpm per km/h falls as
    # the gear rises (PIDs are polled ~7 s apart, so pair each gear with the nearest rpm/speed).
    _fr, res = car24
    g = _sig(res, "Gear").sort("t_log_s")
    v = _sig(res, "VehicleSpeed").sort("t_log_s").select("t_log_s", kmh="value")
    e = _sig(res, "EngineSpeed").sort("t_log_s").select("t_log_s", rpm="value")
    j = g.join_asof(v, on="t_log_s").join_asof(e, on="t_log_s").filter(pl.col("kmh") > 20)
    med = dict(j.group_by("value").agg((pl.col("rpm") / pl.col("kmh")).median()).iter_rows())
    assert set(g["value"].unique()) <= set(map(float, range(8)))
    assert med[5.0] > med[6.0] > med[7.0]
    assert med[7.0] == pytest.approx(21.5, abs=3)  # 1500 rpm at 70 km/h in top gear
