"""Duplicate epoch times: the later epoch of a file with a given UTC supersedes the earlier, whose
used lines go to rejects (``duplicate epoch time``); in a stream, within ``DUP_WINDOW`` epochs."""
from __future__ import annotations

import numpy as np
import polars as pl

from mobility.nmea.sentences import parse_chunk
from mobility.nmea.source import SpanReader
from mobility.schemas import REJECTS

DUP_WINDOW = 10_000
"""Streaming duplicate rule: an epoch is superseded (and rejected) when a later epoch of the same file
with the same UTC follows it within this many epochs (``read_nmea`` also applies it beyond)."""
_REGION_MAX = 32 << 20


def dup_rejects(reader: SpanReader, src: str, drop: pl.DataFrame, allow_no_checksum: bool) -> pl.DataFrame:
    """Rejects (reason ``duplicate epoch time``) for the used lines of the dropped epochs ``drop``
    (columns line_no, last_line_no, byte0, byte1): their byte ranges are read again and parsed, so
    the lines rejected for other reasons inside an epoch's span are not listed twice."""
    if not drop.height:
        return pl.DataFrame(schema=REJECTS)
    d = drop.select("line_no", "last_line_no", "byte0", "byte1").sort("line_no")
    a, b, lo, hi = (d[c].to_numpy() for c in d.columns)
    out = []
    i = 0
    while i < len(a):
        j = i
        while j + 1 < len(a) and lo[j + 1] - hi[j] < (1 << 20) and hi[j + 1] - lo[i] <= _REGION_MAX:
            j += 1
        data = reader.read(int(lo[i]), int(hi[j]))
        line0 = int(a[i])
        sent = parse_chunk(data, line0, src, allow_no_checksum, True)[0]
        used = sent["line_no"].to_numpy()
        k = np.searchsorted(a[i:j + 1], used, side="right") - 1
        used = used[(k >= 0) & (used <= b[i:j + 1][np.maximum(k, 0)])]
        lines = data.split(b"\n")
        out.append(pl.DataFrame({
            "source_file": pl.Series([src] * len(used), dtype=pl.String), "line_no": used,
            "raw": pl.Series([lines[u - line0].decode("latin-1").rstrip("\r\n")[:200]
                              for u in used.tolist()], dtype=pl.String),
            "reason": pl.Series(["duplicate epoch time"] * len(used), dtype=pl.String)},
            schema=REJECTS))
        i = j + 1
    return pl.concat(out)



class Dedup:
    """Drops epochs superseded by a later epoch with the same UTC within ``window`` epochs (in file
    order); holds back the last ``window`` epochs until their successors are known."""

    def __init__(self, reader: SpanReader, src: str, allow_no_checksum: bool, window: int):
        self.reader, self.src, self.allow, self.window = reader, src, allow_no_checksum, window
        self.tail: pl.DataFrame | None = None
        self.n, self.first_line = 0, None

    def push(self, fx: pl.DataFrame | None, final: bool = False):
        parts = [f for f in (self.tail, fx) if f is not None and f.height]
        if not parts:
            return None, None
        fr = pl.concat(parts) if len(parts) > 1 else parts[0]
        k = pl.col("k")
        dup = fr["utc"].is_duplicated()
        if dup.any():           # only then: the next epoch with the same time, within the window
            sub = fr.filter(dup).select("k", nxt=k.shift(-1).over("utc"))
            gone = sub.filter((pl.col("nxt") - pl.col("k")) <= self.window)["k"]
            drop = k.is_in(gone.implode())
        else:
            drop = pl.lit(False)
        decided = pl.lit(True) if final else k <= int(fr["k"][-1]) - self.window
        fr = fr.with_columns(_drop=drop, _dec=decided)
        self.tail = fr.filter(~pl.col("_dec")).drop("_drop", "_dec")
        dec = fr.filter(pl.col("_dec"))
        dropped = dec.filter(pl.col("_drop"))
        kept = dec.filter(~pl.col("_drop")).drop("_drop", "_dec")
        rej = None
        if dropped.height:
            self.n += dropped.height
            if self.first_line is None:
                self.first_line = int(dropped["line_no"].min())
            rej = dup_rejects(self.reader, self.src, dropped, self.allow)
        return kept, rej
