"""CAN FD end to end: frames of up to 64 bytes written by python-can's writers (BLF, ASC; MF4
through asammdf) decode to the values of cantools' ``Database.decode_message`` (the peer), for a
CAN FD DBC written by cantools' own DBC writer (``VFrameFormat`` StandardCAN_FD / ExtendedCAN_FD):
signals past byte 8, little- and big-endian, signed, scaled, float, 64-bit, a signal over more than
8 bytes (the frame-by-frame path), a 12-byte message whose last word runs past its end. FD frames
on a classic DBC message (and classic frames on an FD one) are decoded by id, as cantools does, and
counted (``fd_mismatch``) and warned about."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import can
import cantools
import numpy as np
import polars as pl
import pytest
from cantools.database import Message, Signal
from cantools.database.can import Database
from cantools.database.can.formats.dbc import DbcAttribute, DbcAttributeDefinition, DbcSpecifics
from cantools.database.conversion import BaseConversion

from mobility.can import decode, decode_logs, load_dbcs, read_frames

ROOT = Path(__file__).resolve().parents[1]
PC = Path(__file__).parent / "data" / "python-can"
N = 150  # frames per message


def _sig(name, start, length, bo="little_endian", signed=False, scale=1, offset=0, is_float=False, unit=None):
    return Signal(name, start, length, byte_order=bo, is_signed=signed, unit=unit,
                  conversion=BaseConversion.factory(scale=scale, offset=offset, is_float=is_float))


def fd_dbc_text() -> str:
    """A CAN FD DBC written by cantools' DBC writer (BusType "CAN FD": VFrameFormat per message)."""
    be = "big_endian"
    msgs = [
        Message(0x123, "FD64", 64, [
            _sig("low3", 0, 3),
            _sig("a_le12", 70, 12, scale=0.25, offset=-10, unit="km/h"),          # bytes 8-9
            _sig("b_be_s16", 20 * 8 + 7, 16, bo=be, signed=True, scale=0.1, unit="Nm"),  # bytes 20-21
            _sig("c_le_s32", 260, 32, signed=True, scale=0.001, offset=5),          # bytes 32-36, bit 4
            _sig("d_be21", 40 * 8 + 3, 21, bo=be, scale=2, offset=-100),            # bytes 40-43, from bit 3
            _sig("e_f32", 384, 32, is_float=True),                                  # bytes 48-51
            _sig("f_be_s64", 52 * 8 + 7, 64, bo=be, signed=True),                   # bytes 52-59
            _sig("last_bit", 511, 1),                                               # bit 7 of byte 63
        ], is_fd=True),
        Message(0x18FF1234, "FD12X", 12, [
            _sig("g_be24", 9 * 8 + 7, 24, bo=be, scale=0.5),                        # bytes 9-11: word past the end
            _sig("h_le_s12", 60, 12, signed=True),                                  # bytes 7-8
        ], is_extended_frame=True, is_fd=True),
        Message(0x125, "FDWIDE", 24, [
            _sig("w_le60", 86, 60, scale=0.5),                                      # bytes 10-18: 9 bytes
            _sig("x_be8", 23 * 8 + 7, 8, bo=be),
        ], is_fd=True),
        Message(0x126, "FD8", 8, [_sig("y_le16", 8, 16, signed=True)], is_fd=True),
        Message(0x124, "C8", 8, [_sig("z_le16", 0, 16, scale=0.5)], is_fd=False),
    ]
    bt = DbcAttributeDefinition("BusType", default_value="CAN", kind=None, type_name="STRING")
    spec = DbcSpecifics(attributes={"BusType": DbcAttribute("CAN FD", bt)}, attribute_definitions={"BusType": bt})
    return Database(msgs, dbc_specifics=spec).as_dbc_string()


def _messages() -> list[can.Message]:
    """N frames of each DBC message with random bytes; FD frames (BRS on some) for the FD messages
    and for the classic C8 (the mismatch), classic frames for the FD message FD8 (the reverse)."""
    rng = np.random.default_rng(11)
    spec = [(0x123, False, 64, True), (0x18FF1234, True, 12, True), (0x125, False, 24, True),
            (0x126, False, 8, False), (0x124, False, 12, True)]
    out = []
    for i in range(N):
        for k, (fid, ext, n, fd) in enumerate(spec):
            out.append(can.Message(timestamp=1.0 + i * 0.01 + k * 0.001, arbitration_id=fid, is_extended_id=ext,
                                   is_fd=fd, bitrate_switch=fd and i % 2 == 0, channel=0,
                                   data=bytes(rng.integers(0, 256, n, dtype=np.uint8))))
    return out


@pytest.fixture(scope="module")
def fd_db(tmp_path_factory):
    p = tmp_path_factory.mktemp("dbc") / "fd.dbc"
    p.write_text(fd_dbc_text())
    return p


def test_cantools_reads_the_written_dbc_as_can_fd(fd_db):
    db = cantools.database.load_file(str(fd_db))
    assert {m.name: (m.is_fd, m.length) for m in db.messages} == {
        "FD64": (True, 64), "FD12X": (True, 12), "FDWIDE": (True, 24), "FD8": (True, 8), "C8": (False, 8)}
    assert 'BA_ "VFrameFormat" BO_ 291 14;' in fd_db.read_text()  # StandardCAN_FD


def _expected(db, frames: pl.DataFrame) -> pl.DataFrame:
    rows = []
    for t, fid, data in frames.select("t_log_s", "frame_id", "data").iter_rows():
        for name, v in db.decode_message(fid, data, decode_choices=False).items():
            rows.append((t, fid, name, float(v)))
    return pl.DataFrame(rows, schema={"t_log_s": pl.Float64, "frame_id": pl.UInt32, "signal": pl.String,
                                      "value": pl.Float64}, orient="row")


def _write(kind: str, path: Path, msgs: list[can.Message]) -> None:
    with can.Logger(str(path)) as w:
        for m in msgs:
            w.on_message_received(m)


@pytest.mark.parametrize("kind", ["blf", "asc", "mf4"])
def test_fd_frames_decode_to_cantools_values(tmp_path, fd_db, kind):
    msgs = _messages()
    path = tmp_path / f"fd.{kind}"
    _write(kind, path, msgs)
    log = read_frames(path)
    assert log.frames.height == len(msgs) and log.rejects.height == 0
    assert log.frames["is_fd"].sum() == 4 * N
    assert log.frames["data"].to_list() == [bytes(m.data) for m in msgs]  # every byte intact, in order
    db = cantools.database.load_file(str(fd_db))
    res = decode(log.frames, load_dbcs([fd_db]))
    got = res.signals.select("t_log_s", "frame_id", pl.col("signal").cast(pl.String), "value")
    exp = _expected(db, log.frames)
    key = ["frame_id", "t_log_s", "signal"]
    assert got.height == exp.height == N * (8 + 2 + 2 + 1 + 1)
    assert got.sort(key).equals(exp.sort(key))  # exactly: same float operations as cantools
    assert res.stats["n_decoded_frames"] == len(msgs)
    assert res.rejects.height == 0
    assert res.stats["fd_mismatch"] == {
        "C8": {"frames": N, "fd_frames_on_classic": N, "classic_frames_on_fd": 0},
        "FD8": {"frames": N, "fd_frames_on_classic": 0, "classic_frames_on_fd": N}}


def test_short_fd_frame_is_a_reject_as_cantools_refuses_it(fd_db):
    data = bytes(range(48))  # FD64 is 64 bytes: cantools raises on 48
    with pytest.raises(cantools.database.errors.DecodeError):
        cantools.database.load_file(str(fd_db)).decode_message(0x123, data)
    frames = pl.DataFrame({"t_log_s": [0.0], "channel": ["0"], "frame_id": [0x123], "is_extended": [False],
                           "is_fd": [True], "dlc": [48], "data": [data], "line_no": [1]},
                          schema_overrides={"frame_id": pl.UInt32, "dlc": pl.UInt8})
    res = decode(frames, load_dbcs([fd_db]))
    assert res.signals.height == 0
    assert res.rejects["reason"].to_list() == ["FD64: wrong data size: 48 instead of 64 bytes"]


def test_python_can_fd_fixtures_decode(tmp_path):
    """test_CanFdMessage64.asc (python-can): 64-byte FD frames 0x4EE and 0x1C4D80A7x, first bytes
    A1/B1 02 03 04 ... 64 (python-can's reader has the last byte 0x64 too); a DBC written by
    cantools with signals in the first and the last word."""
    msgs = [Message(0x4EE, "M4EE", 64, [_sig("first_be16", 7, 16, bo="big_endian"), _sig("tail", 480, 32)], is_fd=True),
            Message(0x1C4D80A7, "MX", 64, [_sig("b0", 0, 8), _sig("b3", 24, 8)], is_extended_frame=True, is_fd=True)]
    dbc = tmp_path / "px.dbc"
    dbc.write_text(Database(msgs).as_dbc_string())
    frames = read_frames(PC / "test_CanFdMessage64.asc").frames
    res = decode(frames, load_dbcs([dbc]))
    got = {r["signal"]: r["value"] for r in res.signals.with_columns(pl.col("signal").cast(pl.String)).iter_rows(named=True)}
    assert got == {"first_be16": 0xA102, "tail": 0x64 << 24, "b0": 0xB1, "b3": 0x04}
    db = cantools.database.load_file(str(dbc))
    peer = {}
    for fid, data in frames.select("frame_id", "data").iter_rows():
        peer.update(db.decode_message(fid, data))
    assert got == peer


def test_mismatch_is_a_warning_of_the_can_command(tmp_path, fd_db):
    """``mobility can`` on an FD log whose id is a classic DBC message: decoded, and said."""
    msgs = [m for m in _messages() if m.arbitration_id in (0x124, 0x123)]
    log = tmp_path / "fd.blf"
    _write("blf", log, msgs)
    res = decode_logs([log], load_dbcs([fd_db]))
    assert res.stats["warnings"] == [
        "frames decoded by a DBC message of the other CAN format (matched by id, as cantools does; check that "
        f"the DBC is this bus's): {N} CAN FD frame(s) by classic message C8"]
    out = subprocess.run([sys.executable, "-m", "pipelines.cli", "can", str(log), "--dbc", str(fd_db), "-o",
                          str(tmp_path / "s.parquet")], capture_output=True, text=True, cwd=ROOT, check=True)
    assert "warning: frames decoded by a DBC message of the other CAN format" in out.stderr
    assert f"{2 * N} frames, {N * 9} signal samples" in out.stderr
    assert pl.read_parquet(tmp_path / "s.parquet").height == N * 9
