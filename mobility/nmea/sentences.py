"""One chunk of NMEA text to a sentences frame (one typed row per used sentence) and its rejects:
line validation (``lines``), sentence types from the address bytes, field parsing (``fields``), and
the sentences that cannot be placed in an epoch (no valid time, untimed before the first timed one)."""
from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

import numpy as np
import polars as pl

from mobility.nmea.fields import FIELDS, fields_frame, tod_of, type_exprs
from mobility.nmea.lines import REASONS, Lines, classify, seg_reduce
from mobility.schemas import REJECTS

USED = ("GGA", "RMC", "GNS", "GLL", "VTG", "GSA", "ZDA")
"""Sentence types that carry something for ``gps_fixes`` (others: ``ignored sentence XXX``)."""
MIN_FIELDS = {"GGA": 13, "RMC": 10, "GNS": 11, "GLL": 7, "VTG": 9, "GSA": 18, "ZDA": 5}
TIMED = ("GGA", "RMC", "GNS", "GLL", "ZDA")
_TOD_FROM_BYTES = ("GGA", "RMC", "GNS", "ZDA")    # time of day in field 1

SENT_SCHEMA = {
    "line_no": pl.Int64, "talker": pl.String, "stype": pl.String, "tod_us": pl.Int64,
    "lat": pl.Float64, "lon": pl.Float64, "alt": pl.Float64, "sep": pl.Float64,
    "quality": pl.Int16, "nsat": pl.Int16, "hdop": pl.Float64, "pdop": pl.Float64,
    "vdop": pl.Float64, "speed_kn": pl.Float64, "course": pl.Float64, "date": pl.Date,
    "status": pl.String, "abs_mode": pl.Int8, "a_flag": pl.Boolean, "pos_mode": pl.String,
    "b0": pl.Int64, "b1": pl.Int64,         # byte offsets (in the file) of the line's start and end
}
"""Columns of the sentences frame (one row per used sentence, in line order)."""
_VALUE_COLS = {c: t for c, t in SENT_SCHEMA.items() if c not in ("line_no", "talker", "stype", "b0", "b1")}


@dataclass
class _Chunk:
    """A chunk's bytes and its good lines: ``gidx`` (line indices), ``prop`` (proprietary), body
    range ``bs``..``be`` (after ``$``, up to ``*`` or the line end), ``tcode`` (talker code)."""

    chunk: bytes
    ln: Lines
    arr: np.ndarray
    ap: np.ndarray              # the bytes + 32 padding bytes
    gidx: np.ndarray
    prop: np.ndarray
    bs: np.ndarray
    be: np.ndarray
    tcode: np.ndarray

    @classmethod
    def of(cls, chunk: bytes, ln: Lines) -> _Chunk:
        arr = np.frombuffer(chunk, np.uint8)
        ap = np.concatenate((arr, np.zeros(32, np.uint8)))
        gidx = np.flatnonzero(ln.reason == 0)
        s0 = ln.starts[gidx]
        be = np.where(ln.star[gidx] > s0, ln.star[gidx], ln.ends[gidx])
        tcode = (ap[s0 + 1].astype(np.int32) << 8) | ap[s0 + 2]
        return cls(chunk, ln, arr, ap, gidx, ln.proprietary[gidx], s0 + 1, be, tcode)

    def raw_of(self, idx: np.ndarray) -> list[str]:
        """Raw text (first 200 chars) of the lines at positions ``idx`` (for rejects only)."""
        lb, le = self.ln.line_begin, self.ln.line_end
        return [self.chunk[lb[i]:min(le[i], lb[i] + 240)].decode("latin-1").rstrip("\r\n")[:200]
                for i in np.asarray(idx).tolist()]


def parse_chunk(chunk: bytes, line0: int, src: str, allow_no_checksum: bool, seen_timed: bool = True,
                off: int = 0):
    """Validate and parse one chunk (``line0``: its first line number; ``off``: its byte offset in the
    file; ``seen_timed``: the file had a timed sentence before). Returns (sentences frame, rejects
    frame, sentence-type counter, mode state of untimed sentences before the file's first epoch)."""
    c = _Chunk.of(chunk, classify(chunk, allow_no_checksum))
    counts, parse_rows, why_idx, why_txt = _sentence_types(c)
    sent = _parse_sentences(c, parse_rows, line0, off)
    # timed types without a valid time of day are rejected
    no_time_m = pl.col("stype").is_in(list(TIMED)) & pl.col("tod_us").is_null()
    no_time = sent.filter(no_time_m).select("line_no", "stype")
    if no_time.height:
        sent = sent.filter(~no_time_m)
    sent, lead, lead_mode = _split_leading_untimed(sent, seen_timed)
    rej = _chunk_rejects(c, src, line0, why_idx, why_txt, no_time, lead)
    return sent, rej, counts, lead_mode


def _sentence_types(c: _Chunk):
    """Sentence type of every good line (from the address bytes) -> (counts per type, the rows to
    parse per used type, and the lines set aside: ignored types and too few fields, with reasons)."""
    ap, gidx = c.ap, c.gidx
    # number of fields = commas in the body (between '$' and '*' or the line end) + 1
    nfields = seg_reduce(np.add, (ap == 44).view(np.uint8), c.bs, c.be).astype(np.int64) + 1
    for j in np.flatnonzero(c.be - c.bs >= 255).tolist():
        nfields[j] = c.chunk.count(b",", int(c.bs[j]), int(c.be[j])) + 1
    # sentence type (3 letters after the talker) as an integer code
    s0 = c.ln.starts[gidx]
    code = (ap[s0 + 3].astype(np.int32) << 16) | (ap[s0 + 4].astype(np.int32) << 8) | ap[s0 + 5]
    code = np.where(c.prop, -1, code)
    counts: Counter = Counter()
    why_idx, why_txt = [], []
    # proprietary sentences: type = the whole address
    for j in np.flatnonzero(c.prop).tolist():
        stype = c.chunk[int(c.bs[j]):int(c.be[j])].decode("ascii").split(",", 1)[0]
        counts[stype] += 1
        why_idx.append(j)
        why_txt.append(f"ignored sentence {stype}")
    type_of = {}
    for k, n in pl.Series(code[~c.prop]).value_counts().iter_rows():
        st = bytes([(k >> 16) & 255, (k >> 8) & 255, k & 255]).decode("ascii")
        type_of[k] = st
        counts[st] += n
    parse_rows = {}
    for k, st in type_of.items():
        rows = np.flatnonzero(code == k)
        if st not in MIN_FIELDS:
            why_idx.extend(rows.tolist())
            why_txt.extend([f"ignored sentence {st}"] * len(rows))
            continue
        short = nfields[rows] < MIN_FIELDS[st]
        if short.any():
            why_idx.extend(rows[short].tolist())
            why_txt.extend([f"too few fields for {st}"] * int(short.sum()))
            rows = rows[~short]
        if len(rows):
            parse_rows[st] = rows
    return counts, parse_rows, why_idx, why_txt


def _parse_sentences(c: _Chunk, parse_rows: dict, line0: int, off: int) -> pl.DataFrame:
    """The sentences frame (``SENT_SCHEMA``, in line order) of the rows to parse, per type."""
    if not parse_rows:
        return pl.DataFrame(schema=SENT_SCHEMA)
    cols = sorted({i for st in parse_rows for i in FIELDS[st]})
    ln = c.ln
    fields = fields_frame(c.arr, c.gidx, ln.star, ln.ends, ln.line_begin, ln.line_end, cols)
    parts, pos = [], []
    for st in USED:
        rows = parse_rows.get(st)
        if rows is not None:
            parts.append(_typed_rows(c, fields, st, rows, line0, off))
            pos.append(rows)
    if len(parts) == 1:
        return parts[0]
    sent = pl.concat(parts, rechunk=True)
    allpos = np.concatenate(pos)
    order = np.full(len(c.gidx), -1, np.int64)
    order[allpos] = np.arange(len(allpos))
    return sent[order[order >= 0]]


def _typed_rows(c: _Chunk, fields: pl.DataFrame, st: str, rows: np.ndarray, line0: int,
                off: int) -> pl.DataFrame:
    """Typed columns (``SENT_SCHEMA``) of the sentences of type ``st`` at good-line positions ``rows``."""
    sub = fields.select([f"c{i}" for i in FIELDS[st]])
    if len(rows) != fields.height:
        keep = np.zeros(fields.height, bool)
        keep[rows] = True
        sub = sub.filter(pl.Series(keep))
    ex = type_exprs(st)
    if st in _TOD_FROM_BYTES:
        ex["tod_us"] = tod_of(sub, c.ap, c.ln.starts[c.gidx[rows]], c.be[rows])
    g = c.gidx[rows]
    lb = c.ln.line_begin[g].astype(np.int64)
    le = np.minimum(c.ln.line_end[g] + 1, len(c.arr)).astype(np.int64)
    return sub.select(
        line_no=pl.Series(g.astype(np.int64) + line0), talker=_talker(c.tcode[rows]),
        stype=pl.lit(st, pl.String),
        **{k: (ex[k].cast(t) if k in ex else pl.lit(None, t)) for k, t in _VALUE_COLS.items()},
        b0=pl.Series(lb + off), b1=pl.Series(le + off))


def _talker(tc: np.ndarray):
    """The talker column of sentences with talker codes ``tc`` (a literal when they all agree)."""
    if (tc == tc[0]).all():
        return pl.lit(bytes([tc[0] >> 8, tc[0] & 255]).decode("ascii"), pl.String)
    u = pl.Series(tc).unique().to_list()
    return pl.Series(tc).replace_strict({v: bytes([v >> 8, v & 255]).decode("ascii") for v in u},
                                        return_dtype=pl.String)


def _split_leading_untimed(sent: pl.DataFrame, seen_timed: bool):
    """Untimed sentences (VTG, GSA) before the first timed sentence of a file have no epoch: (the
    other sentences, those leading ones (line_no, stype), the mode state they leave or None)."""
    if seen_timed or not sent.height:
        return sent, sent.clear().select("line_no", "stype"), None
    timed_pos = sent["tod_us"].is_not_null().arg_true()
    k = int(timed_pos[0]) if len(timed_pos) else sent.height
    lead = sent.head(k).select("line_no", "stype")
    lead_modes = sent.head(k)["abs_mode"].drop_nulls()
    lead_mode = int(lead_modes[-1]) if len(lead_modes) else None
    return sent.slice(k), lead, lead_mode


def _chunk_rejects(c: _Chunk, src: str, line0: int, why_idx: list, why_txt: list,
                   no_time: pl.DataFrame, lead: pl.DataFrame) -> pl.DataFrame:
    """Rejects (REJECTS) of the chunk: invalid lines, set-aside types, no time, leading untimed."""
    bad_idx = np.flatnonzero(c.ln.reason != 0)
    reasons = [REASONS[int(k)] for k in c.ln.reason[bad_idx].tolist()]
    widx = c.gidx[np.asarray(why_idx, np.int64)]
    worder = np.argsort(widx, kind="stable")
    widx = widx[worder]
    rej_lines = np.concatenate((bad_idx, widx)).astype(np.int64)
    rej_reason = reasons + [why_txt[i] for i in worder.tolist()]
    t_lines = no_time["line_no"].to_numpy() - line0 if no_time.height else np.zeros(0, np.int64)
    l_lines = lead["line_no"].to_numpy() - line0 if lead.height else np.zeros(0, np.int64)
    rej_reason += [f"no valid time of day in {s}" for s in no_time["stype"].to_list()]
    rej_reason += [f"before the first timed sentence: {s}" for s in lead["stype"].to_list()]
    idx = np.concatenate((rej_lines, t_lines, l_lines)).astype(np.int64)
    rej = pl.DataFrame({"source_file": pl.Series([src] * len(idx), dtype=pl.String),
                        "line_no": idx + line0, "raw": pl.Series(c.raw_of(idx), dtype=pl.String),
                        "reason": pl.Series(rej_reason, dtype=pl.String)},
                       schema={"source_file": pl.String, "line_no": pl.Int64, "raw": pl.String,
                               "reason": pl.String})
    return rej.select(list(REJECTS))
