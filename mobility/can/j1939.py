"""SAE J1939 helpers: parameter-group numbers, source-address-independent matching, BAM/RTS
transport reassembly (TP.CM / TP.DT), "not available"/"error" raw values, and a small built-in
DBC of the parameter groups the mobility model needs.

Identifier layout (SAE J1939-21): priority (3 bits) | EDP | DP | PF (8) | PS (8) | SA (8).
PGN = (id >> 8) & 0x3FFFF; for PDU1 (PF < 240) the PS byte is the destination address and is not
part of the PGN. Matching a DBC message to a frame uses the PGN only (DA and SA ignored), so a DBC
written for source address 0xFE decodes frames sent by 0x00.
"""
from __future__ import annotations

import numpy as np
import polars as pl

TP_CM_PGN = 0xEC00  # 60416 transport protocol connection management
TP_DT_PGN = 0xEB00  # 60160 transport protocol data transfer
TP_CM_BAM = 32
TP_CM_RTS = 16


def pgn_of(frame_id):
    """PGN of 29-bit ids (numpy array or int): PDU1 (PF < 240) drops the destination byte."""
    fid = np.asarray(frame_id, dtype=np.int64)
    pgn = (fid >> 8) & 0x3FFFF
    pf = (fid >> 16) & 0xFF
    out = np.where(pf < 240, pgn & 0x3FF00, pgn)
    return out if out.ndim else int(out)


def is_j1939_db(db) -> bool:
    """A DBC declares itself J1939 by ``BA_ "ProtocolType" "J1939"`` or ``VFrameFormat J1939PG``."""
    try:
        attrs = db.dbc.attributes if db.dbc else {}
        pt = attrs.get("ProtocolType")
        if pt is not None and str(pt.value).upper().startswith("J1939"):
            return True
    except AttributeError:
        pass
    for m in db.messages:
        if is_j1939_message(m):
            return True
    return False


def is_j1939_message(m) -> bool:
    try:
        a = m.dbc.attributes if m.dbc else {}
        vf = a.get("VFrameFormat")
        if vf is not None:
            dfn = vf.definition
            val = vf.value
            name = dfn.choices[val] if getattr(dfn, "choices", None) and isinstance(val, int) else val
            if str(name) == "J1939PG":
                return True
        return any(s.dbc and "SPN" in s.dbc.attributes for s in m.signals)
    except (AttributeError, IndexError, TypeError):
        return False


def not_available(raw: np.ndarray, length: int) -> np.ndarray | None:
    """Mask of J1939 "not available" / "error" raw values (SAE J1939-71 ranges), or None.

    For parameters of 8 bits and more the top byte 0xFE (error) or 0xFF (not available), i.e.
    raw >= 0xFE << (length - 8) (1 byte: 0xFE, 0xFF; 2 bytes: 0xFE00-0xFFFF; 4 bytes: >=0xFE000000).
    For 2-bit discrete states 0b10 (error) and 0b11 (not available). Other widths: no mask.
    """
    if length >= 8:
        return raw >= np.uint64(0xFE << (length - 8))
    if length == 2:
        return raw >= 2
    return None


class TpReassembler:
    """J1939 transport-protocol sessions (BAM broadcast and RTS/CTS connection mode), reassembled
    over a stream of frames chunks: a session that starts in one chunk and ends in a later one (or
    in the next file of a split log) is completed, because the open sessions are kept between
    `feed` calls. Feed chunks in time order; `finish` counts what is still open as incomplete.

    TP.CM (PGN 0xEC00) announces size (bytes 1-2), packet count (byte 3) and the carried PGN
    (bytes 5-7); TP.DT (PGN 0xEB00) packets carry a sequence number (byte 0) and 7 data bytes.
    A session is keyed by (channel, source address, destination address). A completed session
    becomes one virtual frame: id = priority 6 | PGN | SA (PDU1: PGN | DA << 8 | SA), data = the
    announced number of bytes, time = the last packet's, ``line_no`` (and ``source_file``, when the
    frames have one) = the announcement's. Incomplete sessions are counted in
    stats["tp_incomplete"]. The loop runs in Python over TP frames only (low rate).
    """

    def __init__(self):
        self.sessions: dict = {}
        self.stats = {"n_tp_frames": 0, "tp_sessions": 0, "tp_incomplete": 0}

    def feed(self, frames: pl.DataFrame) -> pl.DataFrame:
        """The virtual frames of the sessions completed in this chunk (``frames``' frame columns,
        and ``source_file`` when it has one)."""
        cols = [c for c in ("t_log_s", "channel", "frame_id", "is_extended", "dlc", "data", "line_no", "source_file")
                if c in frames.columns]
        fid = frames["frame_id"].to_numpy()
        ext = frames["is_extended"].to_numpy()
        pgn = pgn_of(fid)
        is_cm = ext & (pgn == TP_CM_PGN)
        is_dt = ext & (pgn == TP_DT_PGN)
        sel = np.flatnonzero(is_cm | is_dt)
        stats = self.stats
        stats["n_tp_frames"] += int(sel.size)
        if sel.size == 0:
            return frames.select(cols).clear()
        sub = frames[sel]
        ts = sub["t_log_s"].to_list()
        chs = sub["channel"].to_list()
        ids = sub["frame_id"].to_list()
        datas = sub["data"].to_list()
        lines = sub["line_no"].to_list()
        srcs = sub["source_file"].to_list() if "source_file" in sub.columns else [None] * sub.height
        cm_flags = is_cm[sel].tolist()
        sessions = self.sessions
        out = {k: [] for k in cols}
        for t, ch, i, d, ln, sf, cm in zip(ts, chs, ids, datas, lines, srcs, cm_flags):
            sa = i & 0xFF
            da = (i >> 8) & 0xFF
            key = (ch, sa, da)
            if cm:
                if len(d) < 8:
                    continue
                ctrl = d[0]
                if ctrl in (TP_CM_BAM, TP_CM_RTS):
                    if key in sessions:
                        stats["tp_incomplete"] += 1
                    size = d[1] | (d[2] << 8)
                    npk = d[3]
                    carried = d[5] | (d[6] << 8) | (d[7] << 16)
                    sessions[key] = {"size": size, "n": npk, "pgn": carried, "buf": {}, "ln": ln, "src": sf}
                elif ctrl == 255 and key in sessions:  # connection abort
                    del sessions[key]
                    stats["tp_incomplete"] += 1
                continue
            s = sessions.get(key)
            if s is None or len(d) < 1:
                continue
            seq = d[0]
            s["buf"][seq] = bytes(d[1:8])
            if len(s["buf"]) >= s["n"] and all(k in s["buf"] for k in range(1, s["n"] + 1)):
                payload = b"".join(s["buf"][k] for k in range(1, s["n"] + 1))[: s["size"]]
                p = s["pgn"]
                if ((p >> 8) & 0xFF) < 240:
                    p = (p & 0x3FF00) | da
                out["t_log_s"].append(t)
                out["channel"].append(ch)
                out["frame_id"].append((6 << 26) | (p << 8) | sa)
                out["is_extended"].append(True)
                out["dlc"].append(min(len(payload), 255))
                out["data"].append(payload)
                out["line_no"].append(s["ln"])
                if "source_file" in out:
                    out["source_file"].append(s["src"])
                stats["tp_sessions"] += 1
                del sessions[key]
        if not out["t_log_s"]:
            return frames.select(cols).clear()
        return pl.DataFrame(out, schema={k: frames.schema[k] for k in cols})

    def finish(self) -> dict:
        """The stats (n_tp_frames, tp_sessions, tp_incomplete), counting sessions left open."""
        self.stats["tp_incomplete"] += len(self.sessions)
        self.sessions = {}
        return dict(self.stats)


def reassemble_tp(frames: pl.DataFrame) -> tuple[pl.DataFrame, dict]:
    """Reassemble the J1939 transport sessions of one frames table (`TpReassembler` on one
    chunk): the virtual frames and the stats (n_tp_frames, tp_sessions, tp_incomplete)."""
    tp = TpReassembler()
    virtual = tp.feed(frames)
    return virtual, tp.finish()


#: Built-in parameter groups (SAE J1939-71 layouts; names as in CSS Electronics' J1939 DBC),
#: used for PGNs that no given DBC defines. Source address 0xFE: matched by PGN anyway.
BUILTIN_DBC = """VERSION ""

NS_ :

BS_:

BU_:

BO_ 2364540158 EEC1: 8 Vector__XXX
 SG_ EngineTorqueMode : 0|4@1+ (1,0) [0|15] "" Vector__XXX
 SG_ ActlEngPrcntTorqueHighResolution : 4|4@1+ (0.125,0) [0|0.875] "%" Vector__XXX
 SG_ DriversDemandEngPercentTorque : 8|8@1+ (1,-125) [-125|125] "%" Vector__XXX
 SG_ ActualEnginePercentTorque : 16|8@1+ (1,-125) [-125|125] "%" Vector__XXX
 SG_ EngineSpeed : 24|16@1+ (0.125,0) [0|8031.875] "rpm" Vector__XXX
 SG_ SrcAddrssOfCntrllngDvcForEngCtrl : 40|8@1+ (1,0) [0|255] "" Vector__XXX
 SG_ EngineStarterMode : 48|4@1+ (1,0) [0|15] "" Vector__XXX
 SG_ EngineDemandPercentTorque : 56|8@1+ (1,-125) [-125|125] "%" Vector__XXX

BO_ 2364539902 EEC2: 8 Vector__XXX
 SG_ AccelPedalPos1 : 8|8@1+ (0.4,0) [0|100] "%" Vector__XXX
 SG_ EnginePercentLoadAtCurrentSpeed : 16|8@1+ (1,0) [0|250] "%" Vector__XXX

BO_ 2364540414 ETC2: 8 Vector__XXX
 SG_ TransSelectedGear : 0|8@1+ (1,-125) [-125|125] "" Vector__XXX
 SG_ TransActualGearRatio : 8|16@1+ (0.001,0) [0|64.255] "" Vector__XXX
 SG_ TransCurrentGear : 24|8@1+ (1,-125) [-125|125] "" Vector__XXX

BO_ 2566844926 CCVS1: 8 Vector__XXX
 SG_ TwoSpeedAxleSwitch : 0|2@1+ (1,0) [0|3] "" Vector__XXX
 SG_ ParkingBrakeSwitch : 2|2@1+ (1,0) [0|3] "" Vector__XXX
 SG_ WheelBasedVehicleSpeed : 8|16@1+ (0.00390625,0) [0|250.996] "km/h" Vector__XXX
 SG_ CruiseCtrlActive : 24|2@1+ (1,0) [0|3] "" Vector__XXX
 SG_ BrakeSwitch : 28|2@1+ (1,0) [0|3] "" Vector__XXX
 SG_ ClutchSwitch : 30|2@1+ (1,0) [0|3] "" Vector__XXX

BO_ 2566845182 LFE1: 8 Vector__XXX
 SG_ EngineFuelRate : 0|16@1+ (0.05,0) [0|3212.75] "l/h" Vector__XXX
 SG_ EngineInstantaneousFuelEconomy : 16|16@1+ (0.001953125,0) [0|125.5] "km/l" Vector__XXX
 SG_ EngineThrottleValve1Position1 : 48|8@1+ (0.4,0) [0|100] "%" Vector__XXX

BO_ 2566811390 HRW: 8 Vector__XXX
 SG_ FrontAxleLeftWheelSpeed : 0|16@1+ (0.00390625,0) [0|250.996] "km/h" Vector__XXX
 SG_ FrontAxleRightWheelSpeed : 16|16@1+ (0.00390625,0) [0|250.996] "km/h" Vector__XXX
 SG_ RearAxleLeftWheelSpeed : 32|16@1+ (0.00390625,0) [0|250.996] "km/h" Vector__XXX
 SG_ RearAxleRightWheelSpeed : 48|16@1+ (0.00390625,0) [0|250.996] "km/h" Vector__XXX

BO_ 2566841342 EC1: 40 Vector__XXX
 SG_ EngSpeedAtIdlePoint1 : 0|16@1+ (0.125,0) [0|8031.875] "rpm" Vector__XXX
 SG_ EngPercentTorqueAtIdlePoint1 : 16|8@1+ (1,-125) [-125|125] "%" Vector__XXX
 SG_ EngSpeedAtPoint2 : 24|16@1+ (0.125,0) [0|8031.875] "rpm" Vector__XXX
 SG_ EngSpeedAtHighIdlePoint6 : 120|16@1+ (0.125,0) [0|8031.875] "rpm" Vector__XXX
 SG_ EngineReferenceTorque : 152|16@1+ (1,0) [0|64255] "Nm" Vector__XXX

BA_DEF_ "ProtocolType" STRING ;
BA_DEF_DEF_ "ProtocolType" "";
BA_ "ProtocolType" "J1939";
"""

_builtin = None


def builtin_db():
    """The built-in J1939 parameter groups (EEC1, EEC2, ETC2, CCVS1, LFE1, HRW, EC1) as a cantools
    database, so they decode through the same path as user DBCs (and compare with cantools)."""
    global _builtin
    if _builtin is None:
        from mobility.can.dbc import database

        _builtin = database().load_string(BUILTIN_DBC, database_format="dbc")
    return _builtin
