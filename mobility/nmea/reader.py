"""Reading NMEA files: one file streamed in file order (``stream_file``: chunks -> sentences ->
epochs -> dates -> duplicates -> fixes), and ``read_nmea``, the whole table in memory."""
from __future__ import annotations

import datetime as dt
import gzip
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import polars as pl

from mobility.errors import InputError
from mobility.nmea import duplicates
from mobility.nmea.dates import Dates
from mobility.nmea.duplicates import Dedup, dup_rejects
from mobility.nmea.epochs import R_REPEATED, form_epochs, repeated_in_epoch
from mobility.nmea.fields import KNOT_MPS
from mobility.nmea.sentences import SENT_SCHEMA, parse_chunk
from mobility.nmea.source import SpanReader, check_args, check_file, iter_chunks
from mobility.schemas import GPS_FIXES, REJECTS, conform

INTERNAL = ("byte0", "byte1", "k")
"""Internal columns of the fixes of ``stream_file`` (dropped from the readers' results)."""
_SPILL_MIN_EPOCHS = 100_000


@dataclass
class NmeaResult:
    """What ``read_nmea`` returns: ``fixes`` (GPS_FIXES + mode, rmc_status, pos_mode, talker), ``rejects``
    (REJECTS) and ``stats`` (lines, sentences, epochs, rejects, span, rate_hz, warnings)."""

    fixes: pl.DataFrame
    rejects: pl.DataFrame
    stats: dict = field(default_factory=dict)


def fixes_of(ep: pl.DataFrame, src: str) -> pl.DataFrame:
    """``gps_fixes`` columns (+ mode, rmc_status, pos_mode, talker, sentence_mask, last_line_no and the internal
    byte0/byte1) of resolved epochs."""
    return conform(ep.select(
        "utc", lat_deg="lat", lon_deg="lon", alt_msl_m="alt", geoid_sep_m="sep",
        alt_hae_m=pl.col("alt") + pl.col("sep"), speed_mps=pl.col("speed_kn") * KNOT_MPS,
        course_deg="course", fix_quality="quality", num_sats="nsat", hdop="hdop", pdop="pdop",
        vdop="vdop", source_file=pl.lit(src, pl.String), line_no="line_no",
        mode=pl.col("mode").fill_null(1), rmc_status="status", pos_mode="pos_mode", talker="talker",
        sentence_mask="sentence_mask", last_line_no="last_line", byte0="byte0", byte1="byte1", k="k",
    ), GPS_FIXES, "gps_fixes")


@dataclass
class _ParseState:
    """What one file's chunks carry from one to the next."""

    src: str
    allow_no_checksum: bool
    counts: Counter = field(default_factory=Counter)
    reasons: Counter = field(default_factory=Counter)
    line0: int = 1                      # line number of the next chunk's first line
    off: int = 0                        # byte offset of the next chunk
    seen_timed: bool = False
    carry_mode: int | None = None       # mode state after the last sentence so far
    epoch0: int = 0                     # number of the next epoch
    notes: dict = field(default_factory=dict)  # iter_chunks' notes (a truncated gzip stream)


def stream_file(path: Path, src: str, date, allow_no_checksum: bool, chunk_lines: int, spill: bool,
                info: dict) -> Iterator[tuple[pl.DataFrame | None, pl.DataFrame | None]]:
    """One file, in file order: (fixes with internal columns or None, rejects or None) per step.
    ``info`` gets counts, lines, warnings, backwards and duplicate counts when the file is done."""
    st = _ParseState(src, allow_no_checksum)
    warnings: list[str] = []
    dates = Dates(src, date, spill, max(chunk_lines, _SPILL_MIN_EPOCHS))
    reader = SpanReader(path)
    dedup = Dedup(reader, src, allow_no_checksum, duplicates.DUP_WINDOW)
    frozen = [0, None]  # sentences repeated within an epoch, first line
    try:
        for sent, rej in _whole_epochs(path, chunk_lines, st):
            rep = repeated_in_epoch(sent)
            if rep.any():  # a clock that does not advance: the repeats are rejected, and said
                gone = sent.filter(pl.Series(rep))
                sent = sent.filter(pl.Series(~rep))
                rej = pl.concat([rej, _span_rejects(reader, src, gone)]).sort("line_no")
                frozen[0] += gone.height
                frozen[1] = frozen[1] or int(gone["line_no"][0])
            out_rej = rej if rej.height else None
            if sent.height:
                ep, st.carry_mode = form_epochs(sent, st.carry_mode, st.epoch0)
                st.epoch0 = int(ep["epoch"][-1]) + 1
                for res in dates.push(ep):
                    fx, drej = dedup.push(fixes_of(res, src))
                    yield fx, (pl.concat([out_rej, drej]) if out_rej is not None and drej is not None
                               else out_rej if drej is None else drej)
                    out_rej = None
            if out_rej is not None:
                yield None, out_rej
        if not dates.k:
            top = st.reasons.most_common(2)
            why = "; ".join(f"{k}: {v}" for k, v in top) if top else "empty file"
            raise InputError(src, f"no usable NMEA epoch in {st.line0 - 1} lines ({why})")
        for res in dates.finish(warnings):
            yield dedup.push(fixes_of(res, src))
        yield dedup.push(None, final=True)
    except OSError as exc:
        raise InputError(src, f"cannot read file: {exc.strerror or exc}") from exc
    except (EOFError, gzip.BadGzipFile) as exc:
        raise InputError(src, f"cannot read gzip file: {exc}") from exc
    finally:
        dates.close()
        reader.close()
    if st.notes.get("truncated"):
        warnings.append(f"{src}: {st.notes['truncated']}")
    if frozen[0]:
        warnings.append(f"{src}: time of day did not advance: {frozen[0]} sentences repeat a type within "
                        f"one epoch (first at line {frozen[1]}); rejected")
    info.update(lines=st.line0 - 1, counts=st.counts, warnings=warnings,
                back=(dates.back_n, dates.back_line), dup=[dedup.n, dedup.first_line], reader_path=path)


def _span_rejects(reader: SpanReader, src: str, rows: pl.DataFrame) -> pl.DataFrame:
    """Rejects (reason ``R_REPEATED``) of sentence rows, their text read back by byte range
    (neighbouring rows in one read)."""
    b0, b1 = rows["b0"].to_numpy(), rows["b1"].to_numpy()
    raw: list[str] = []
    i = 0
    while i < len(b0):
        j = i
        while j + 1 < len(b0) and b0[j + 1] - b1[j] < (1 << 16) and b1[j + 1] - b0[i] <= (32 << 20):
            j += 1
        data = reader.read(int(b0[i]), int(b1[j]))
        raw += [data[int(a - b0[i]):int(b - b0[i])].decode("latin-1").rstrip("\r\n")[:200]
                for a, b in zip(b0[i:j + 1], b1[i:j + 1])]
        i = j + 1
    return pl.DataFrame({"source_file": [src] * rows.height, "line_no": rows["line_no"], "raw": raw,
                         "reason": [R_REPEATED.format(t) for t in rows["stype"].to_list()]}, schema=REJECTS)


def _whole_epochs(path: Path, chunk_lines: int, st: _ParseState) -> Iterator[tuple[pl.DataFrame, pl.DataFrame]]:
    """(sentences, rejects) per chunk of the file, the sentences cut at epoch boundaries: the last
    epoch of a chunk is held back (it may continue in the next chunk) except in the last chunk."""
    carry = pl.DataFrame(schema=SENT_SCHEMA)
    chunks = iter_chunks(path, chunk_lines, st.notes)
    pending = next(chunks, None)
    while pending is not None:
        nxt = next(chunks, None)
        sent, rej, cnt, lead_mode = parse_chunk(pending, st.line0, st.src, st.allow_no_checksum,
                                                st.seen_timed, st.off)
        if nxt is None and st.notes.get("truncated") and not pending.endswith(b"\n") and rej.height:
            last = st.line0 + pending.count(b"\n")  # the line the gzip stream cuts off
            rej = rej.with_columns(reason=pl.when(pl.col("line_no") == last)
                                   .then(pl.lit("truncated gzip stream (cut-off last line)"))
                                   .otherwise(pl.col("reason")))
        if lead_mode is not None:   # mode state from GSA sentences before the first epoch
            st.carry_mode = lead_mode
        st.seen_timed = st.seen_timed or sent.height > 0
        st.line0 += pending.count(b"\n") + (0 if pending.endswith(b"\n") else 1)
        st.off += len(pending)
        st.counts.update(cnt)
        st.reasons.update(rej["reason"].to_list())
        sent = pl.concat([carry, sent]) if carry.height else sent
        if nxt is not None and sent.height:
            tod_ff = sent["tod_us"].forward_fill().backward_fill()
            change = np.flatnonzero((tod_ff != tod_ff.shift(1)).fill_null(True).to_numpy())
            cut = int(change[-1]) if len(change) else 0
            carry, sent = sent.slice(cut), sent.slice(0, cut)
        else:
            carry = pl.DataFrame(schema=SENT_SCHEMA)
        pending = nxt
        yield sent, rej


def file_warnings(src: str, info: dict) -> list[str]:
    """The warnings of one file (``info`` from ``stream_file``), with time going backwards and
    duplicate epoch times."""
    w = list(info["warnings"])
    nb, lb = info["back"]
    if nb:
        w.append(f"{src}: time goes backwards {nb} times (first at line {lb})")
    nd, ld = info["dup"]
    if nd:
        w.append(f"{src}: {nd} duplicate epoch times (first at line {ld}); the later epoch is kept")
    return w


def read_nmea(paths, date: dt.date | None = None, allow_no_checksum: bool = False,
              chunk_lines: int = 250_000) -> NmeaResult:
    """Read NMEA 0183 files into the ``gps_fixes`` table (one row per receiver epoch), in memory.

    ``paths``: a path or a list of paths (each file is read on its own; results are concatenated and
    sorted by UTC). ``date``: UTC date for logs whose sentences carry no date. ``allow_no_checksum``:
    accept sentences without ``*hh``. ``chunk_lines``: lines per chunk (bounds the text held at once;
    the result itself is ~100 B per epoch - for logs larger than RAM use ``iter_nmea`` or
    ``write_nmea_parquet``). Returns ``NmeaResult(fixes, rejects, stats)``. Raises ``InputError`` for
    an unreadable file, a file with no usable epoch, or a log without any date when ``date`` is not
    given. See the package docstring for the epoch, date and rollover rules.
    """
    paths = check_args(paths, chunk_lines)
    all_fixes, all_rej, warnings = [], [], []
    counts: Counter = Counter()
    nlines = 0
    for p in paths:
        fx, rjs, info = _read_file(check_file(p), str(p), date, allow_no_checksum, chunk_lines)
        all_fixes.append(fx)
        all_rej.extend(rjs)
        counts.update(info["counts"])
        nlines += info["lines"]
        warnings.extend(file_warnings(str(p), info))
    fixes = pl.concat(all_fixes)
    if len(all_fixes) > 1:
        fixes = fixes.sort("utc", maintain_order=True)
    rejects = (pl.concat(all_rej).sort("source_file", "line_no", maintain_order=True) if all_rej
               else pl.DataFrame(schema=REJECTS))
    rejects = conform(rejects, REJECTS, "rejects")
    utc = fixes["utc"]
    dts = utc.diff().dt.total_microseconds().drop_nulls()
    dts = dts.filter(dts > 0)
    stats = {
        "files": [str(p) for p in paths],
        "lines": nlines,
        "sentences": dict(sorted(counts.items())),
        "epochs": fixes.height,
        "lines_used": nlines - rejects.height,
        "rejects": dict(Counter(rejects["reason"].to_list()).most_common()),
        "span": (utc.min(), utc.max()),
        "rate_hz": (1e6 / float(dts.median())) if len(dts) else None,
        "warnings": warnings,
    }
    return NmeaResult(fixes=fixes, rejects=rejects, stats=stats)


def _read_file(path: Path, src: str, date, allow_no_checksum: bool, chunk_lines: int):
    """One file in memory: (fixes sorted by UTC, list of rejects frames, info of ``stream_file``),
    with every duplicate epoch time resolved (also those further apart than the streaming window)."""
    info: dict = {}
    fxs, rjs = [], []
    for fx, rj in stream_file(path, src, date, allow_no_checksum, chunk_lines, False, info):
        if fx is not None and fx.height:
            fxs.append(fx)
        if rj is not None and rj.height:
            rjs.append(rj)
    fx = pl.concat(fxs)
    fxs.clear()
    # duplicates further apart than the streaming window (only after time went backwards)
    if fx["utc"].is_duplicated().any():
        keep = fx.with_row_index("_i").group_by("utc").agg(pl.col("_i").max())["_i"]
        is_kept = pl.int_range(pl.len()).is_in(keep.implode())
        drop = fx.filter(~is_kept)
        reader = SpanReader(path)
        try:
            rjs.append(dup_rejects(reader, src, drop, allow_no_checksum))
        finally:
            reader.close()
        nd, ld = info["dup"]
        info["dup"] = [nd + drop.height, min(ld, int(drop["line_no"].min())) if ld else
                       int(drop["line_no"].min())]
        fx = fx.filter(is_kept)
    return fx.sort("utc", maintain_order=True).drop(INTERNAL), rjs, info
