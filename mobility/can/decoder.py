"""Decode CAN frames to the ``can_signals`` table with DBC files (cantools), J1939 and OBD-II.

Vectorised over all frames of a message at once: the payloads of those frames become one
(n, 8) uint8 matrix, viewed as little- and big-endian uint64 words; each signal is a shift and
mask computed from cantools' own ``start``/``length``/``byte_order`` (Motorola start bits
converted as cantools does: ``8*(start//8) + 7 - start%8`` is the MSB's sequential bit). Then
sign extension, IEEE float views, and ``raw * scale + offset`` exactly as cantools'
conversions do, so every value equals ``Message.decode(data, decode_choices=False)``.
Multiplexed messages and messages longer than 8 bytes (J1939 transport groups such as EC1) go
through cantools' ``decode`` frame by frame (they are rare).

Values: choices (value tables) give the raw numeric value (``decode_choices=False``). For J1939
messages (a DBC declaring ProtocolType J1939 / VFrameFormat J1939PG or SPN attributes, a match
by PGN across source addresses, or the built-in groups) raw "not available"/"error" values
(see `j1939.not_available`) become null.

Matching order per frame: exact (frame_id, is_extended) in the given DBCs (first DBC wins);
then, with ``j1939=True``, an extended frame matches a DBC message with the same PGN (source
address ignored; for PDU1 groups the destination address is ignored too; PGNs defined twice in
the DBCs with different layouts are not matched by PGN); then the built-in J1939 groups
(`j1939.BUILTIN_DBC`: EEC1, EEC2, ETC2, CCVS1, LFE1, HRW, EC1; a user DBC message of the same
name that lacks some of their signals gets those decoded too, e.g. the CSS demo DBC's EEC1 with
only EngineSpeed still yields ActualEnginePercentTorque); then, with ``obd2=True``, OBD-II mode 01
responses (`obd2`). J1939 BAM / RTS-CTS transport sessions are reassembled first (their TP.CM /
TP.DT frames count as ``n_transport_frames``). ``j1939=False``: exact ids only, no transport
reassembly, no built-in groups, no not-available nulls (plain cantools semantics).

A DBC message matched by PGN decodes frames of any source address; caveat: a non-J1939 DBC with
29-bit ids (e.g. a data logger's) could match foreign frames that share its PGN bits; pass
``j1939=False`` for such buses. Rejects carry ``source_file`` from a ``source_file`` column of
the frames table when there is one.
"""
from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

import cantools
import numpy as np
import polars as pl

from mobility.can import j1939 as J
from mobility.can import obd2 as O
from mobility.errors import InputError
from mobility.schemas import CAN_SIGNALS, REJECTS


@dataclass
class DecodeResult:
    signals: pl.DataFrame
    stats: dict = field(default_factory=dict)
    rejects: pl.DataFrame = field(default_factory=lambda: pl.DataFrame(schema=REJECTS))


CANTOOLS_SUFFIXES = (".dbc", ".kcd", ".sym", ".arxml", ".cdd")


def load_dbcs(paths) -> list[cantools.database.Database]:
    """Load CAN databases (DBC, or any format cantools reads); a cantools Database passes
    through. Raises `InputError` naming the file that cannot be loaded."""
    if isinstance(paths, (str, Path)):
        paths = [paths]
    out = []
    for p in paths or []:
        if isinstance(p, cantools.database.can.Database):
            out.append(p)
            continue
        p = Path(p)
        if not p.is_file():
            raise InputError(p, "CAN database (DBC) not found")
        db = None
        err = None
        # cantools picks the format from the extension; a file named otherwise (recognised as a DBC
        # by its content, mobility.landing.sniff_file) is read as a DBC
        fmt = None if p.suffix.lower() in CANTOOLS_SUFFIXES else "dbc"
        for strict in (True, False):
            try:
                db = cantools.database.load_file(str(p), database_format=fmt, strict=strict)
                break
            except Exception as e:  # cantools raises ParseError, UnsupportedDatabaseFormatError, ...
                err = e
        if db is None:
            msg = str(err).splitlines()[0] if str(err) else type(err).__name__
            raise InputError(p, f"cannot load CAN database: {msg[:300]}")
        if not isinstance(db, cantools.database.can.Database):
            raise InputError(p, "not a CAN database (DBC/KCD/SYM/ARXML with CAN messages)")
        out.append(db)
    return out


# ------------------------------------------------------------------------------------- payloads

def payload_matrix(data: pl.Series, width: int = 8) -> tuple[np.ndarray, np.ndarray]:
    """(n, width) uint8 matrix of the payloads (zero padded/truncated) and their lengths, built
    from the Arrow buffers (no per-frame Python objects)."""
    n = len(data)
    if n == 0:
        return np.zeros((0, width), np.uint8), np.zeros(0, np.int64)
    arr = data.rechunk().to_arrow(compat_level=pl.CompatLevel.oldest())
    if hasattr(arr, "combine_chunks"):
        arr = arr.combine_chunks()
    bufs = arr.buffers()
    off_dtype = np.int64 if str(arr.type) == "large_binary" else np.int32
    offsets = np.frombuffer(bufs[1], dtype=off_dtype)[arr.offset: arr.offset + n + 1].astype(np.int64)
    raw = np.frombuffer(bufs[2], dtype=np.uint8) if bufs[2] is not None else np.zeros(0, np.uint8)
    lengths = np.diff(offsets)
    if arr.null_count:
        valid = ~np.asarray(arr.is_null().to_numpy(zero_copy_only=False))
        lengths = np.where(valid, lengths, 0)
    if (lengths == width).all() and offsets[-1] - offsets[0] == n * width:
        return raw[offsets[0]: offsets[-1]].reshape(n, width).copy(), lengths
    mat = np.zeros((n, width), np.uint8)
    cols = np.arange(width)
    mask = cols[None, :] < lengths[:, None]
    idx = offsets[:-1, None] + cols[None, :]
    mat[mask] = raw[idx[mask]]
    return mat, lengths


def _signal_raw(sig, w_le: np.ndarray, w_be: np.ndarray) -> np.ndarray:
    """Unsigned raw value (uint64) of a signal from the payload words (messages <= 8 bytes)."""
    length = sig.length
    mask = np.uint64((1 << length) - 1) if length < 64 else np.uint64(0xFFFFFFFFFFFFFFFF)
    if sig.byte_order == "little_endian":
        return (w_le >> np.uint64(sig.start)) & mask
    msb = 8 * (sig.start // 8) + (7 - sig.start % 8)
    shift = 64 - msb - length
    return (w_be >> np.uint64(shift)) & mask


def _scale(sig, raw_u: np.ndarray) -> np.ndarray:
    """cantools' raw -> scaled conversion, vectorised (same float operations)."""
    length = sig.length
    if sig.is_float:
        if length == 32:
            return raw_u.astype(np.uint32).view(np.float32).astype(np.float64) * sig.scale + sig.offset
        if length == 64:
            return raw_u.view(np.float64) * sig.scale + sig.offset
        raise ValueError(f"float signal of {length} bits")
    if sig.is_signed:
        if length == 64:
            raw = raw_u.view(np.int64)
        else:  # two's complement sign extension in uint64 arithmetic: (x ^ m) - m
            m = np.uint64(1 << (length - 1))
            raw = ((raw_u ^ m) - m).view(np.int64)
    else:
        raw = raw_u
    conv = sig.conversion
    scale, offset = conv.scale, conv.offset
    if scale == 1 and offset == 0:
        return raw.astype(np.float64)
    if isinstance(scale, int) and isinstance(offset, int) and length < 53:
        return (raw.astype(np.int64) * scale + offset).astype(np.float64)
    return raw.astype(np.float64) * scale + offset


# ------------------------------------------------------------------------------------- matching

class _Catalog:
    """DBC messages with their match keys."""

    def __init__(self, dbcs, j1939: bool):
        self.msgs: list = []
        self.j1939_flag: list[bool] = []
        self.exact: dict[tuple[int, bool], int] = {}
        self.pgn: dict[int, int] = {}
        self.builtin_pgn: dict[int, int] = {}
        self.supplement: dict[int, tuple] = {}  # user msg -> (builtin msg, signal names it lacks)
        for db in dbcs:
            jdb = J.is_j1939_db(db)
            for m in db.messages:
                k = len(self.msgs)
                self.msgs.append(m)
                self.j1939_flag.append(jdb or J.is_j1939_message(m))
                self.exact.setdefault((m.frame_id, bool(m.is_extended_frame)), k)
                if j1939 and m.is_extended_frame:
                    p = J.pgn_of(m.frame_id)
                    prev = self.pgn.get(p)
                    if prev is None:
                        self.pgn[p] = k
                    elif prev >= 0 and not _same_layout(self.msgs[prev], m):
                        self.pgn[p] = -1  # ambiguous
        if j1939:
            for m in J.builtin_db().messages:
                p = J.pgn_of(m.frame_id)
                if p in self.pgn:
                    k = self.pgn[p]
                    if k >= 0 and self.msgs[k].name == m.name:
                        have = {s.name for s in self.msgs[k].signals}
                        extra = [s.name for s in m.signals if s.name not in have]
                        if extra:
                            self.supplement[k] = (m, extra)
                    continue
                k = len(self.msgs)
                self.msgs.append(m)
                self.j1939_flag.append(True)
                self.builtin_pgn[p] = k

    def match(self, fid: int, ext: bool) -> tuple[int, str]:
        k = self.exact.get((fid, ext))
        if k is not None:
            return k, "exact"
        if ext:
            p = J.pgn_of(fid)
            k = self.pgn.get(p)
            if k is not None and k >= 0:
                return k, "pgn"
            k = self.builtin_pgn.get(p)
            if k is not None:
                return k, "builtin"
        return -1, ""


def _same_layout(a, b) -> bool:
    return a.length == b.length and [(s.name, s.start, s.length) for s in a.signals] == [
        (s.name, s.start, s.length) for s in b.signals]


# ------------------------------------------------------------------------------------- decode

def _rows(base: pl.DataFrame, msg_name: str, sig, values: np.ndarray, null_mask: np.ndarray | None) -> pl.DataFrame:
    v = pl.Series("value", values, dtype=pl.Float64)
    if null_mask is not None and null_mask.any():
        v = pl.when(pl.Series(null_mask)).then(None).otherwise(v)
        v = pl.select(v.alias("value")).to_series()
    return base.with_columns(
        message=pl.lit(msg_name, pl.String), signal=pl.lit(sig.name, pl.String), value=v,
        unit=pl.lit(sig.unit or None, pl.String),
    )


def _decode_vectorised(m, sub: pl.DataFrame, mat: np.ndarray, na_rule: bool, only=None, name=None) -> list[pl.DataFrame]:
    w = np.zeros((len(mat), 8), np.uint8)
    w[:, : min(8, mat.shape[1])] = mat[:, :8]
    w_le = w.view("<u8").ravel()
    w_be = w.view(">u8").ravel().astype(np.uint64)
    base = sub.select("t_log_s", "channel", "frame_id")
    out = []
    for sig in m.signals:
        if only is not None and sig.name not in only:
            continue
        raw = _signal_raw(sig, w_le, w_be)
        vals = _scale(sig, raw)
        na = J.not_available(raw, sig.length) if (na_rule and not sig.is_float) else None
        out.append(_rows(base, name or m.name, sig, vals, na))
    return out


def _decode_per_frame(m, sub: pl.DataFrame, na_rule: bool, source: str, only=None, name=None):
    """cantools decode, frame by frame (multiplexed / long messages). Reassembled J1939
    transport groups may be shorter than the DBC length (EC1 is 39 or 40 bytes): they decode
    with ``allow_truncated=True`` (signals beyond the data are left out), as cantools does."""
    cols = {"t_log_s": [], "channel": [], "frame_id": [], "signal": [], "value": [], "unit": []}
    sigs = {s.name: s for s in m.signals}
    rej = []
    for t, ch, fid, data, ln, tpv in sub.select("t_log_s", "channel", "frame_id", "data", "line_no", "tp_virtual").iter_rows():
        try:
            vals = m.decode(data, decode_choices=False, allow_truncated=tpv)
            raws = m.decode(data, decode_choices=False, scaling=False, allow_truncated=tpv) if na_rule else None
        except Exception as e:
            rej.append((source, ln, f"{fid:X}#{bytes(data).hex().upper()}", f"{m.name}: {e}"[:200]))
            continue
        for sname, v in vals.items():
            if only is not None and sname not in only:
                continue
            s = sigs[sname]
            if na_rule and not s.is_float:
                r = int(raws[sname]) & ((1 << s.length) - 1)
                mask = J.not_available(np.array([r], dtype=np.uint64), s.length)
                if mask is not None and mask[0]:
                    v = None
            cols["t_log_s"].append(t)
            cols["channel"].append(ch)
            cols["frame_id"].append(fid)
            cols["signal"].append(sname)
            cols["value"].append(None if v is None else float(v))
            cols["unit"].append(s.unit or None)
    df = pl.DataFrame(cols, schema={"t_log_s": pl.Float64, "channel": pl.String, "frame_id": pl.UInt32,
                                    "signal": pl.String, "value": pl.Float64, "unit": pl.String})
    df = df.with_columns(message=pl.lit(name or m.name, pl.String))
    rj = pl.DataFrame(rej, schema=REJECTS, orient="row") if rej else None
    return df, rj


def _empty_signals() -> pl.DataFrame:
    return pl.DataFrame(schema=CAN_SIGNALS)


def decode(frames: pl.DataFrame, dbcs: Iterable = (), *, obd2: bool = True, j1939: bool = True) -> DecodeResult:
    """Decode a frames table (`mobility.can.read_frames`) to ``can_signals`` rows.

    Returns signals (schema CAN_SIGNALS; rows grouped by message and signal, each group in frame
    order - sort by t_log_s if you need one time line; grouping keeps the decode fast and the
    Parquet row groups small), stats (n_frames, frames_per_id,
    n_decoded_frames, undecoded_ids {hex id: frames}, coverage = decoded share of frames, TP and
    OBD-II counts, match kinds per message) and rejects (frames whose DLC is shorter than the
    DBC message's, multiplexer values not in the DBC, ...).
    """
    dbcs = list(dbcs or [])
    if "line_no" not in frames.columns:
        frames = frames.with_row_index("line_no").with_columns(pl.col("line_no").cast(pl.Int64))
    source = ""
    if "source_file" in frames.columns and frames.height:
        source = str(frames["source_file"][0])
    frames = frames.select("t_log_s", "channel", "frame_id", "is_extended", "dlc", "data", "line_no")
    n_frames = frames.height
    stats: dict = {"n_frames": n_frames}
    if n_frames == 0:
        stats.update(n_decoded_frames=0, coverage=None, frames_per_id={}, undecoded_ids={})
        return DecodeResult(_empty_signals(), stats)

    tp_virtual = frames.clear()
    tp_ids = np.zeros(n_frames, bool)
    if j1939:
        tp_virtual, tpst = J.reassemble_tp(frames)
        stats.update(tpst)
        fid = frames["frame_id"].to_numpy()
        pg = J.pgn_of(fid)
        tp_ids = frames["is_extended"].to_numpy() & np.isin(pg, (J.TP_CM_PGN, J.TP_DT_PGN))
    cat = _Catalog(dbcs, j1939)

    ids = frames.group_by("frame_id", "is_extended").len()
    keys = []
    for fid, ext, _n in ids.iter_rows():
        k, kind = cat.match(int(fid), bool(ext))
        keys.append((fid, ext, k, kind))
    keymap = pl.DataFrame(keys, schema={"frame_id": pl.UInt32, "is_extended": pl.Boolean, "msg": pl.Int64,
                                        "kind": pl.String}, orient="row")
    work = frames.with_columns(tp=pl.Series(tp_ids), tp_virtual=pl.lit(False))
    if tp_virtual.height:
        vkeys = [(int(f), True) for f in tp_virtual["frame_id"].unique().to_list()]
        extra = [(f, e, *cat.match(f, e)) for f, e in vkeys]
        keymap = pl.concat([keymap, pl.DataFrame(extra, schema=keymap.schema, orient="row")]).unique(
            ["frame_id", "is_extended"], keep="first")
        work = pl.concat([work, tp_virtual.with_columns(tp=pl.lit(False), tp_virtual=pl.lit(True))])
    work = work.join(keymap, on=["frame_id", "is_extended"], how="left", maintain_order="left")

    parts: list[pl.DataFrame] = []
    rejects: list[pl.DataFrame] = []
    decoded_mask_rows = 0
    match_kinds: dict[str, str] = {}
    by_msg = work.filter(pl.col("msg") >= 0).partition_by("msg", as_dict=True)
    for (k,), sub in by_msg.items():
        m = cat.msgs[k]
        kind = sub["kind"][0]
        match_kinds[m.name] = kind
        na_rule = j1939 and (cat.j1939_flag[k] or kind in ("pgn", "builtin"))
        length = m.length
        mat, lengths = payload_matrix(sub["data"], max(8, length))
        short = (lengths < length) & ~sub["tp_virtual"].to_numpy()
        if short.any():
            bad = sub.filter(pl.Series(short))
            rejects.append(bad.select(
                source_file=pl.lit(source), line_no="line_no",
                raw=pl.format("{}#{}", pl.col("frame_id").cast(pl.Int64).map_elements(lambda x: f"{x:X}", return_dtype=pl.String),
                              pl.col("data").bin.encode("hex").str.to_uppercase()).str.slice(0, 200),
                reason=pl.format("{}: wrong data size: {} instead of {} bytes", pl.lit(m.name), pl.col("dlc"), pl.lit(length)),
            ))
            sub = sub.filter(pl.Series(~short))
            mat = mat[~short]
        if sub.height == 0:
            continue
        if length <= 8 and not m.is_multiplexed() and not getattr(m, "is_container", False):
            parts.extend(_decode_vectorised(m, sub, mat, na_rule))
            decoded_mask_rows += sub.filter(~pl.col("tp")).height
        else:
            df, rj = _decode_per_frame(m, sub, na_rule, source)
            parts.append(df)
            if rj is not None:
                rejects.append(rj)
            decoded_mask_rows += sub.filter(~pl.col("tp")).height - (rj.height if rj is not None else 0)
        if k in cat.supplement:  # built-in J1939 signals the user's message does not define
            bm, extra = cat.supplement[k]
            if bm.length <= 8:
                parts.extend(_decode_vectorised(bm, sub, mat, True, only=set(extra), name=m.name))
            else:
                df, _rj = _decode_per_frame(bm, sub, True, source, only=set(extra), name=m.name)
                parts.append(df)

    if obd2:
        cand = work.filter(pl.col("msg") < 0)
        if cand.height:
            isobd = O.is_obd2_response_id(cand["frame_id"].to_numpy(), cand["is_extended"].to_numpy())
            cand = cand.filter(pl.Series(isobd))
        if cand.height:
            mat, lengths = payload_matrix(cand["data"], 8)
            df, ost, dec = O.decode_obd2(
                cand["t_log_s"].to_numpy(), cand["channel"].to_numpy(), cand["frame_id"].to_numpy(), mat, lengths)
            stats.update(ost)
            decoded_mask_rows += int(dec.sum())
            if df is not None:
                parts.append(df)

    cols = list(CAN_SIGNALS)
    signals = pl.concat([p.select(cols) for p in parts]) if parts else _empty_signals()
    if dict(signals.schema) != CAN_SIGNALS:
        signals = signals.select([pl.col(c).cast(t) for c, t in CAN_SIGNALS.items()])

    real = work.head(n_frames)  # the original frames (virtual TP rows follow)
    per_id = real.group_by("frame_id", "is_extended", "msg").len().sort("frame_id")
    stats["frames_per_id"] = {f"0x{f:X}{'x' if e else ''}": n for f, e, _m, n in per_id.iter_rows()}
    und = per_id.filter(pl.col("msg") < 0)
    if obd2:
        und = und.filter(~pl.Series(O.is_obd2_response_id(und["frame_id"].to_numpy(), und["is_extended"].to_numpy())))
    tp_frames = int(tp_ids.sum())
    stats["undecoded_ids"] = {
        f"0x{f:X}{'x' if e else ''}": n for f, e, _m, n in und.iter_rows()
        if not (e and J.pgn_of(int(f)) in (J.TP_CM_PGN, J.TP_DT_PGN))
    }
    stats["n_decoded_frames"] = int(decoded_mask_rows)
    stats["n_transport_frames"] = tp_frames
    stats["coverage"] = (decoded_mask_rows + tp_frames) / n_frames
    stats["messages"] = match_kinds
    stats["signals"] = signals.height
    rej = pl.concat(rejects).select([pl.col(c).cast(t) for c, t in REJECTS.items()]) if rejects else pl.DataFrame(schema=REJECTS)
    stats["rejects"] = rej.height
    return DecodeResult(signals, stats, rej)
