"""J1939 on real CANedge truck logs (CSS Electronics): PGN matching across source addresses, BAM
transport reassembly (EC1 reference torque), not-available/error raw values as null."""
from __future__ import annotations

from pathlib import Path

import cantools
import numpy as np
import polars as pl
import pytest

from mobility.can import decode, load_dbcs, model_inputs, read_frames
from mobility.can import j1939 as J
from mobility.can.formats import FRAMES

DATA = Path(__file__).parent / "data"
CSS = DATA / "css-electronics"
TRUCK_IDLE = CSS / "11111111_00000012_00000001.MF4"
TRUCK_OFF = CSS / "FCBF0606_00003482_00000001-60B621D9.MF4"


@pytest.fixture(scope="module")
def idle():
    return read_frames(TRUCK_IDLE).frames


@pytest.fixture(scope="module")
def off():
    return read_frames(TRUCK_OFF).frames


def _ec1_ref(signals: pl.DataFrame) -> list[float]:
    return signals.filter((pl.col("message") == "EC1") & (pl.col("signal") == "EngineReferenceTorque"))["value"].unique().to_list()


def test_bam_ec1_reference_torque_2386_nm(idle):
    # CSS README: reassembled EC1 (PGN 65251) gives reference engine torque SPN 544 = 2386 N·m, idle 650 rpm
    res = decode(idle, [])
    assert _ec1_ref(res.signals) == [2386.0]
    idle_pt = res.signals.filter((pl.col("message") == "EC1") & (pl.col("signal") == "EngSpeedAtIdlePoint1"))
    assert idle_pt["value"].unique().to_list() == [650.0]
    assert res.stats["tp_sessions"] > 0 and res.stats["tp_incomplete"] == 0


def test_bam_ec1_reference_torque_630_nm_with_tp_dbc(off):
    # CSS README: FCBF0606 BAM carries EC1 with reference torque 630 N·m, idle 850 rpm;
    # tp_j1939.dbc (source address 0xFE) defines EC1 with EngineSpeedAtPoint5 only.
    dbs = load_dbcs([CSS / "tp_j1939.dbc"])
    res = decode(off, dbs)
    assert _ec1_ref(res.signals) == [630.0]
    assert res.stats["messages"]["EC1"] == "pgn"
    # the DBC's own signal equals cantools on the reassembled payload
    ec1 = dbs[0].get_message_by_name("EC1")
    tp, _ = J.reassemble_tp(off)
    ec1_frames = tp.filter(pl.Series(J.pgn_of(tp["frame_id"].to_numpy()) == 0xFEE3))
    exp = sorted(ec1.decode(d, decode_choices=False, allow_truncated=True)["EngineSpeedAtPoint5"] for d in ec1_frames["data"])
    got = sorted(res.signals.filter(pl.col("signal") == "EngineSpeedAtPoint5")["value"].to_list())
    assert got == exp


def test_bam_reassembly_by_hand():
    # a BAM of 10 bytes in 2 packets from SA 0x31 carrying PGN 0xFEE3
    cm = bytes([32, 10, 0, 2, 0xFF, 0xE3, 0xFE, 0x00])
    dt1 = bytes([1]) + bytes(range(7))
    dt2 = bytes([2]) + bytes([7, 8, 9, 0xFF, 0xFF, 0xFF, 0xFF])
    rows = [(0.0, "1", 0x1CECFF31, True, False, 8, cm, 1), (0.05, "1", 0x1CEBFF31, True, False, 8, dt1, 2),
            (0.10, "1", 0x1CEBFF31, True, False, 8, dt2, 3)]
    tp, st = J.reassemble_tp(pl.DataFrame(rows, schema=FRAMES, orient="row"))
    assert st["tp_sessions"] == 1
    assert tp["data"][0] == bytes(range(10))
    assert J.pgn_of(tp["frame_id"][0]) == 0xFEE3 and tp["frame_id"][0] & 0xFF == 0x31
    assert tp["t_log_s"][0] == 0.10


def test_demo_dbc_with_source_address_fe_decodes_frames_from_00(idle):
    # CSS-Electronics-SAE-J1939-DEMO.dbc: EEC1 id 0x8CF004FE (SA 0xFE); the truck sends 0x0CF00400.
    dbs = load_dbcs([CSS / "CSS-Electronics-SAE-J1939-DEMO.dbc"])
    res = decode(idle, dbs)
    eec1 = dbs[0].get_message_by_name("EEC1")
    frames = idle.filter(pl.col("frame_id") == 0x0CF00400)
    exp = [eec1.decode(d, decode_choices=False)["EngineSpeed"] for d in frames["data"]]
    got = res.signals.filter((pl.col("message") == "EEC1") & (pl.col("signal") == "EngineSpeed"))
    assert got.height == len(exp) == frames.height
    assert sorted(got["value"].to_list()) == sorted(exp)
    assert np.median(exp) == 650.0  # README: engine speed 650 rpm at idle
    assert res.stats["messages"]["EEC1"] == "pgn"
    # built-in EEC1 signals the demo DBC lacks are still decoded (actual torque 7 %)
    tq = res.signals.filter(pl.col("signal") == "ActualEnginePercentTorque")["value"]
    assert tq.median() == 7.0


def test_engine_torque_nm_from_ec1(idle):
    # 7 % x 2386 N·m = 167.02 N·m at idle (CSS README)
    res = decode(idle, [])
    mi = model_inputs(res.signals, {"engine_speed_rpm": "EEC1.EngineSpeed",
                                    "engine_torque": "EEC1.ActualEnginePercentTorque"}, [])
    tq = mi.filter(pl.col("input") == "engine_torque_nm")["value"]
    assert tq.median() == pytest.approx(0.07 * 2386)


def test_not_available_bytes_are_null(off):
    # FCBF0606: EEC1 driver's demand torque byte is 0xFF / 0xFE (README): null, not 130 %.
    res = decode(off, [])
    dd = res.signals.filter(pl.col("signal") == "DriversDemandEngPercentTorque")
    raw = off.filter(pl.col("frame_id") == 0x0CF00400)["data"].map_elements(lambda d: d[1], return_dtype=pl.Int64)
    assert dd.height == raw.len()
    assert dd["value"].null_count() == int((raw >= 0xFE).sum()) > 0
    assert res.signals.filter(pl.col("signal") == "EngineSpeed")["value"].max() == 0.0


def test_not_available_rule_on_j1939_dbc_random_payloads():
    db = cantools.database.load_file(str(DATA / "cantools" / "j1939.dbc"))  # ProtocolType J1939
    assert J.is_j1939_db(db)
    rng = np.random.default_rng(5)
    m = db.get_message_by_name("Message1")
    datas = [bytes(rng.integers(0, 256, 8, dtype=np.uint8)) for _ in range(400)] + [b"\xFE" + bytes(7), b"\xFF" * 8]
    rows = [(i * 0.01, "0", m.frame_id, True, False, 8, d, i) for i, d in enumerate(datas)]
    res = decode(pl.DataFrame(rows, schema=FRAMES, orient="row"), [db])
    got = res.signals.filter(pl.col("signal") == "Signal1").sort("t_log_s")["value"].to_list()
    for d, g in zip(datas, got):
        if d[0] >= 0xFE:
            assert g is None
        else:
            assert g == m.decode(d, decode_choices=False)["Signal1"]


def test_j1939_off_means_exact_ids_only(idle):
    dbs = load_dbcs([CSS / "CSS-Electronics-SAE-J1939-DEMO.dbc"])
    res = decode(idle, dbs, j1939=False)
    assert res.signals.filter(pl.col("message") == "EEC1").height == 0


@pytest.mark.parametrize("path", [TRUCK_IDLE, TRUCK_OFF], ids=lambda p: p.name)
def test_all_builtin_group_values_equal_cantools(path):
    """Every value of the built-in J1939 groups (8-byte ones), matched by PGN across source
    addresses, equals cantools' decode of the built-in message on the same frame, except raw
    not-available/error values, which are null."""
    fr = read_frames(path).frames
    res = decode(fr, [])
    db = J.builtin_db()
    pg = J.pgn_of(fr["frame_id"].to_numpy())
    checked = 0
    for m in db.messages:
        if m.length > 8:
            continue
        sub = fr.filter(pl.Series(fr["is_extended"].to_numpy() & (pg == J.pgn_of(m.frame_id))))
        if sub.height == 0:
            continue
        for s in m.signals:
            exp = []
            for d in sub["data"]:
                raw = m.decode(d, decode_choices=False, scaling=False)[s.name]
                na = J.not_available(np.array([raw], dtype=np.uint64), s.length)
                exp.append(None if (na is not None and na[0]) else float(m.decode(d, decode_choices=False)[s.name]))
            got = res.signals.filter((pl.col("message") == m.name) & (pl.col("signal") == s.name)).sort("t_log_s")
            assert got.height == len(exp), (m.name, s.name)
            assert got["value"].to_list() == exp, (m.name, s.name)
            checked += len(exp)
    assert checked > 1000
