"""Streaming NMEA files in bounded memory: ``iter_nmea`` (chunks of fixes and rejects, with the
stats when exhausted) and ``write_nmea_parquet`` (straight into Parquet files, atomically)."""
from __future__ import annotations

import datetime as dt
from collections import Counter
from contextlib import ExitStack
from pathlib import Path

import numpy as np
import polars as pl

from mobility.io import atomic_path
from mobility.nmea.reader import INTERNAL, file_warnings, stream_file
from mobility.nmea.source import check_args, check_file
from mobility.schemas import GPS_FIXES, REJECTS, conform

FIXES_SCHEMA = {**GPS_FIXES, "mode": pl.Int8, "rmc_status": pl.String, "pos_mode": pl.String, "talker": pl.String,
                "sentence_mask": pl.Int16, "last_line_no": pl.Int64}
"""Columns and dtypes of the fixes frames of ``read_nmea`` / ``iter_nmea`` (GPS_FIXES + extras)."""


def _median_of_counts(vc: dict[int, int]) -> float | None:
    n = sum(vc.values())
    if not n:
        return None
    vals = sorted(vc)
    cum = np.cumsum([vc[v] for v in vals])

    def at(i):
        return vals[int(np.searchsorted(cum, i, side="right"))]
    return float(at(n // 2)) if n % 2 else (at(n // 2 - 1) + at(n // 2)) / 2.0


class _Tally:
    """The stream's stats, chunk by chunk: epochs, UTC span, time steps in file order, reject reasons."""

    def __init__(self):
        self.n_ep = 0
        self.lo = self.hi = self.prev = None
        self.dts: Counter = Counter()
        self.reasons: Counter = Counter()

    def add(self, fx: pl.DataFrame, rj: pl.DataFrame) -> None:
        if fx.height:
            utc = fx["utc"]
            self.n_ep += fx.height
            mn, mx = utc.min(), utc.max()
            self.lo = mn if self.lo is None or (mn is not None and mn < self.lo) else self.lo
            self.hi = mx if self.hi is None or (mx is not None and mx > self.hi) else self.hi
            d = utc.diff().dt.total_microseconds()
            if self.prev is not None and utc[0] is not None:
                d[0] = int((utc[0] - self.prev) / dt.timedelta(microseconds=1))
            d = d.drop_nulls()
            d = d.filter(d > 0)
            if len(d):
                self.dts.update(dict(d.value_counts().iter_rows()))
            self.prev = utc[-1]
        self.reasons.update(rj["reason"].to_list())

    def stats(self, paths: list, nlines: int, counts: Counter, warnings: list[str]) -> dict:
        med = _median_of_counts(self.dts)
        return {
            "files": [str(p) for p in paths],
            "lines": nlines,
            "sentences": dict(sorted(counts.items())),
            "epochs": self.n_ep,
            "lines_used": nlines - sum(self.reasons.values()),
            "rejects": dict(self.reasons.most_common()),
            "span": (self.lo, self.hi),
            "rate_hz": (1e6 / med) if med else None,
            "warnings": warnings,
        }


class NmeaStream:
    """What ``iter_nmea`` returns: an iterator of ``(fixes, rejects)`` frame pairs in file order, and
    ``stats`` (same keys as ``read_nmea``'s), filled in when the iteration is exhausted (``done``
    becomes True; until then ``stats`` is empty)."""

    def __init__(self, paths, date, allow_no_checksum, chunk_lines):
        self.paths = check_args(paths, chunk_lines)
        self.stats: dict = {}
        self.done = False
        self._gen = self._run(date, allow_no_checksum, chunk_lines)

    def __iter__(self):
        return self

    def __next__(self) -> tuple[pl.DataFrame, pl.DataFrame]:
        return next(self._gen)

    def close(self) -> None:
        self._gen.close()

    def _run(self, date, allow_no_checksum, chunk_lines):
        empty_fx = pl.DataFrame(schema=FIXES_SCHEMA)
        empty_rj = pl.DataFrame(schema=REJECTS)
        counts: Counter = Counter()
        warnings: list[str] = []
        nlines = 0
        tally = _Tally()
        for p in self.paths:
            src = str(p)
            path = check_file(p)
            info: dict = {}
            for fx, rj in stream_file(path, src, date, allow_no_checksum, chunk_lines, True, info):
                fx = empty_fx if fx is None else fx.drop(INTERNAL)
                rj = empty_rj if rj is None else conform(rj.sort("line_no", maintain_order=True),
                                                         REJECTS, "rejects")
                if not (fx.height or rj.height):
                    continue
                tally.add(fx, rj)
                yield fx, rj
            counts.update(info["counts"])
            nlines += info["lines"]
            warnings.extend(file_warnings(src, info))
        self.stats = tally.stats(self.paths, nlines, counts, warnings)
        self.done = True


def iter_nmea(paths, date: dt.date | None = None, allow_no_checksum: bool = False,
              chunk_lines: int = 250_000) -> NmeaStream:
    """Stream NMEA 0183 files as ``(fixes_chunk, rejects_chunk)`` pairs in bounded memory.

    Same arguments and rules as ``read_nmea``; frames have the columns of ``read_nmea``'s (fixes:
    ``FIXES_SCHEMA``; rejects: REJECTS, sorted by line within a chunk). Returns an ``NmeaStream``:
    iterate it; its ``stats`` (as ``read_nmea``'s) are filled in once it is exhausted.

    Memory is bounded by ``chunk_lines`` plus small carried state (date, mode, last epoch, the last
    ``DUP_WINDOW`` epochs for the duplicate rule), except that epochs before the file's first RMC-A /
    ZDA date are held back until such a date appears (the anchor choice is made for the whole file);
    beyond ``max(chunk_lines, 100_000)`` held-back epochs they go to a temporary Arrow IPC file (in
    ``tempfile.gettempdir()``, removed afterwards), so a GGA-only or no-fix log needs temporary disk
    of ~200 B per epoch, not RAM.

    Differences from ``read_nmea`` (none for logs whose time never goes backwards): rows stay in file
    order (``read_nmea`` sorts by UTC); a duplicate epoch time is resolved (later epoch kept, earlier
    rejected) only when the later epoch follows within ``DUP_WINDOW`` epochs of the same file;
    ``stats['rate_hz']`` uses the time steps in file order (also across files), ties in
    ``stats['rejects']`` are in the order they were met. An ``InputError`` for a file (no usable
    epoch, no date) is raised when that file ends, after its earlier rejects were yielded.
    """
    return NmeaStream(paths, date, allow_no_checksum, chunk_lines)


def write_nmea_parquet(paths, out_path, rejects_path=None, **kw) -> dict:
    """Stream NMEA files (``iter_nmea(paths, **kw)``) into a Parquet file of fixes at ``out_path``
    (and of rejects at ``rejects_path``), in bounded memory; returns the stats. Rows are in file
    order (see ``iter_nmea``). Each output is written to a temporary file next to it and moved into
    place (``mobility.io.atomic_path``) only when everything was read; on error nothing is left
    behind and earlier outputs stay as they were."""
    stream = iter_nmea(paths, **kw)
    outs = [(Path(out_path), FIXES_SCHEMA)]
    if rejects_path is not None:
        outs.append((Path(rejects_path), REJECTS))
    # row groups of about one chunk's epochs (GGA+RMC: 2 lines per epoch), at least 8192 rows
    flush_rows = max(kw.get("chunk_lines", 250_000) // 2, 8192)
    try:
        with ExitStack() as stack:
            sinks = []
            for path, schema in outs:
                tmp = stack.enter_context(atomic_path(path))
                sinks.append(stack.enter_context(_ParquetSink(tmp, schema, flush_rows)))
            for pair in stream:
                for sink, f in zip(sinks, pair):
                    sink.add(f)
            for sink in sinks:      # every file complete before any is moved into place
                sink.finish()
    except BaseException:
        stream.close()
        raise
    return stream.stats


class _ParquetSink:
    """A Parquet file written in row groups of at least ``flush_rows`` rows (frames buffered until then)."""

    def __init__(self, path: Path, schema: dict, flush_rows: int):
        import pyarrow.parquet as pq

        self.schema = pl.DataFrame(schema=schema).to_arrow().schema
        self.writer = pq.ParquetWriter(path, self.schema)
        self.buf: list[pl.DataFrame] = []
        self.rows = 0
        self.flush_rows = flush_rows

    def add(self, f: pl.DataFrame) -> None:
        if f.height:
            self.buf.append(f)
            self.rows += f.height
            if self.rows >= self.flush_rows:
                self.flush()

    def flush(self) -> None:
        if self.buf:
            self.writer.write_table(pl.concat(self.buf).to_arrow().cast(self.schema))
            self.buf.clear()
            self.rows = 0

    def finish(self) -> None:
        self.flush()
        self.writer.close()
        self.writer = None

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        if self.writer is not None:     # an error: close the half-written file (then removed)
            try:
                self.writer.close()
            except Exception:  # noqa: BLE001 - cleanup only
                pass
