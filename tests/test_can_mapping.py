"""mission.toml [can] mapping to the model's inputs, and GNSS time pairs for clock alignment."""
from __future__ import annotations

import datetime as dt
from pathlib import Path

import can
import numpy as np
import polars as pl
import pytest

from mobility.can import decode, gnss_time_pairs, load_dbcs, model_inputs, read_frames
from mobility.errors import InputError

DATA = Path(__file__).parent / "data"
CSS = DATA / "css-electronics"
C2K = DATA / "comma2k19" / "Example_1" / "b0c9d2329ad1606b_2018-08-02--08-34-47" / "40" / "processed_log" / "CAN"


@pytest.fixture(scope="module")
def rav4_candump(tmp_path_factory):
    """comma2k19 raw_can bus 0 written as candump text (payloads padded to 8 bytes: the npy S8
    array drops trailing zero bytes)."""
    t = np.load(C2K / "raw_can" / "t")
    src = np.load(C2K / "raw_can" / "src")
    addr = np.load(C2K / "raw_can" / "address")
    data = np.load(C2K / "raw_can" / "data")
    sel = src == 0
    p = tmp_path_factory.mktemp("rav4") / "rav4.log"
    with open(p, "w") as f:
        for ti, a, d in zip(t[sel], addr[sel], data[sel]):
            payload = d.ljust(8, bytes(1)).hex().upper()
            f.write(f"({ti:.6f}) can0 {a:03X}#{payload}\n")
    return p


def test_rav4_wheel_speeds_average_equals_comma_speed(rav4_candump):
    fr = read_frames(rav4_candump)
    assert fr.stats["n_frames"] == sum(1 for _ in can.LogReader(str(rav4_candump)))  # same count as python-can
    dbs = load_dbcs([DATA / "comma2k19" / "toyota_wheel_speeds.dbc"])
    res = decode(fr.frames, dbs)
    cfg = {"wheel_speed_rpm": ["WHEEL_SPEEDS.WHEEL_SPEED_FL", "WHEEL_SPEEDS.WHEEL_SPEED_FR",
                               "WHEEL_SPEEDS.WHEEL_SPEED_RL", "WHEEL_SPEEDS.WHEEL_SPEED_RR"]}
    mi = model_inputs(res.signals, cfg, dbs)
    ws = mi.filter(pl.col("input") == "wheel_speed_mps").sort("t_log_s")
    # comma's processed_log: wheel_speed [FL, FR, RL, RR] in m/s and speed = their mean
    ref_t = np.load(C2K / "speed" / "t")
    ref_v = np.load(C2K / "speed" / "value").ravel()
    assert ws.height == len(ref_t) == 4974
    np.testing.assert_allclose(ws["t_log_s"].to_numpy(), ref_t, atol=1e-6)
    np.testing.assert_allclose(ws["value"].to_numpy(), ref_v, atol=1e-9)
    wheels = np.load(C2K / "wheel_speed" / "value")
    fl = res.signals.filter(pl.col("signal") == "WHEEL_SPEED_FL").sort("t_log_s")["value"].to_numpy() / 3.6
    np.testing.assert_allclose(fl, wheels[:, 0], atol=1e-9)


def _truck():
    fr = read_frames(CSS / "11111111_00000012_00000001.MF4").frames
    dbs = load_dbcs([CSS / "CSS-Electronics-SAE-J1939-DEMO.dbc"])
    return decode(fr, dbs).signals, dbs


def test_explicit_mapping_truck():
    sig, dbs = _truck()
    cfg = {"engine_speed_rpm": "EEC1.EngineSpeed", "engine_torque": "EEC1.ActualEnginePercentTorque",
           "reference_torque_nm": 2000, "vehicle_speed": "CCVS1.WheelBasedVehicleSpeed",
           "brake_on": "CCVS1.BrakeSwitch", "clutch_engaged": "!CCVS1.ClutchSwitch", "gear": "ETC2.TransCurrentGear"}
    mi = model_inputs(sig, cfg, dbs)
    by = dict(mi.group_by("input").agg(pl.col("value").median()).iter_rows())
    assert by["engine_speed_rpm"] == 650.0
    assert by["engine_torque_nm"] == pytest.approx(0.07 * 2000)  # config reference wins over EC1's 2386
    assert by["vehicle_speed_mps"] == 0.0
    assert by["engine_torque_pct"] == pytest.approx(7.0)  # the % as logged, kept beside the N·m
    assert set(mi["input"].unique()) <= {"engine_speed_rpm", "engine_torque_nm", "engine_torque_pct",
                                         "vehicle_speed_mps", "brake_on", "clutch_engaged", "gear"}
    assert set(mi.filter(pl.col("input").is_in(["brake_on", "clutch_engaged"]))["value"].unique()) <= {0.0, 1.0}


def test_unknown_signal_lists_nearest_names():
    sig, dbs = _truck()
    with pytest.raises(InputError) as e:
        model_inputs(sig, {"engine_speed_rpm": "EEC1.EngSpeed"}, dbs)
    assert "EEC1.EngineSpeed" in str(e.value)
    assert "mission.toml [can]" in str(e.value)


def test_percent_torque_without_reference_is_an_error():
    fr = read_frames(CSS / "3BA199E2_00000164_00000002-60FE415D.MF4").frames
    sig = decode(fr, []).signals  # OBD2 torque % but no PID 0x63 in this log
    with pytest.raises(InputError, match="reference"):
        model_inputs(sig, {"engine_torque": "OBD2.ActualEngineTorque"}, [])
    mi = model_inputs(sig, {"engine_torque": "OBD2.ActualEngineTorque", "reference_torque_nm": 300}, [])
    n = sig.filter(pl.col("signal") == "ActualEngineTorque").height
    assert mi.filter(pl.col("input") == "engine_torque_nm").height == n
    assert mi.filter(pl.col("input") == "engine_torque_pct").height == n  # the % kept as logged


def test_auto_mapping_without_config():
    sig, dbs = _truck()
    mi = model_inputs(sig, {"dbc": ["x.dbc"]}, dbs)
    assert {"engine_speed_rpm", "engine_torque_nm", "vehicle_speed_mps", "brake_on", "clutch_engaged"} <= set(mi["input"])
    assert mi.filter(pl.col("input") == "engine_torque_nm")["value"].median() == pytest.approx(0.07 * 2386)


def test_gnss_time_pairs_offset_matches_readme():
    # CSS README: GNSS Epoch is 4.36 s (median) behind the logger clock in 3BA199E2
    fr = read_frames(CSS / "3BA199E2_00000164_00000002-60FE415D.MF4")
    sig = decode(fr.frames, load_dbcs([CSS / "canmod-gps.dbc"])).signals
    pairs = gnss_time_pairs(sig)
    assert pairs is not None and pairs.columns == ["t_log_s", "gnss_utc_s"]
    assert pairs.height == 571
    t0 = fr.stats["start_time_utc"].replace(tzinfo=dt.UTC).timestamp()
    off = (pairs["gnss_utc_s"] - (pairs["t_log_s"] + t0)).median()
    assert off == pytest.approx(-4.36, abs=0.01)
    assert gnss_time_pairs(decode(fr.frames, []).signals) is None
