"""A set of CAN logs decoded in bounded memory, chunk by chunk, on one time line.

`LogStream(paths, dbcs, base_dir, keep=...)` reads every file in chunks (``iter_frames``:
``chunk_bytes`` of text, BLF container batches, MF4 records), merges the files' chunks into one
time-ordered stream (a k-way merge at chunk granularity: frames are released up to the earliest
"last time" among the files still being read, so overlapping files interleave as one sorted
table would), decodes each merged chunk with one `Decoder` (J1939 transport sessions and OBD-II
pairs span chunks and files), and yields the decoded ``can_signals`` chunks from `signals()`. On
the way it keeps what the rest of the mission needs, all small: the `SignalIndex` of the mapped
signals (the model inputs and GNSS time pairs are built from it in one pass), the rejects (reader
rejects, decode rejects, undecoded frames), and the stats. Memory is set by the chunk size and
the mapped signals' samples, not by the length of the logs.

Order: each file's chunks are taken in file order and each chunk is sorted by time (stable); a
file whose times run backwards by more than a chunk is decoded in file order (J1939 sessions
still pair by order; the model inputs are sorted by time). MF4 files are read whole and sorted
(their channel groups come one after the other, each in time order; CANedge loggers split logs
into files of minutes).

    ls = LogStream(paths, dbcs, base_dir=mission_dir, keep=wanted(can_cfg))
    for chunk in ls.signals():      # consume all of it (write it, or collect it)
        ...
    ls.rejects, ls.stats, ls.start_utc, ls.index
"""
from __future__ import annotations

import datetime as dt
from collections.abc import Iterator
from pathlib import Path

import polars as pl

from mobility.can.decoder import Decoder
from mobility.can.formats import iter_frames, read_frames, sniff_can
from mobility.can.mapping import SignalIndex
from mobility.schemas import REJECTS, empty

#: text read per chunk: ~160,000 candump frames, ~1 M decoded values; the working set is a few
#: hundred bytes per frame of the chunk
CHUNK_BYTES = 8 << 20
#: MF4 records per slice fed to the decoder (MF4 files are read whole, see the module doc)
CHUNK_FRAMES = 200_000


class LogStream:
    """Decode the CAN logs ``paths`` with ``dbcs`` chunk by chunk (module doc).

    ``base_dir``: ``source_file`` is each path relative to it (a mission folder), else the path as
    given. ``keep(message, signal)``: which signals' samples the `SignalIndex` keeps (None: all).
    """

    def __init__(self, paths, dbcs, base_dir: str | Path | None = None, *, keep=None,
                 chunk_bytes: int = CHUNK_BYTES, chunk_frames: int = CHUNK_FRAMES):
        self.paths = [Path(p) for p in paths]
        self.base_dir = base_dir
        self.decoder = Decoder(dbcs, reject_undecoded=True)
        self.index = SignalIndex(keep)
        self.chunk_bytes = chunk_bytes
        self.chunk_frames = chunk_frames
        self.stats: dict = {"files": len(self.paths), "n_frames": 0, "per_file": {}}
        self.start_utc: dt.datetime | None = None
        self._rejects: list[pl.DataFrame] = []
        self._starts: dict[str, dt.datetime] = {}
        self.rejects: pl.DataFrame = empty(REJECTS)
        self.n_signals = 0

    def _source(self, p: Path) -> str:
        return str(p.relative_to(self.base_dir)) if self.base_dir is not None else str(p)

    def _file_chunks(self, k: int) -> Iterator[pl.DataFrame]:
        """One file's frames, chunk by chunk, each sorted by time, tagged with source_file; reader
        rejects and stats go to the stream's."""
        p = self.paths[k]
        src = self._source(p)
        per = self.stats["per_file"].setdefault(src, {})

        def take(log):
            st = log.stats
            for key in ("format", "t0_epoch_s", "warning"):
                if isinstance(st.get(key), int | float | str):
                    per[key] = st[key]
            for key in ("n_frames", "messages", "rejects"):
                per[key] = per.get(key, 0) + int(st.get(key, 0))
            if st.get("t_first_s") is not None:
                per["t_first_s"] = min(per.get("t_first_s", st["t_first_s"]), st["t_first_s"])
                per["t_last_s"] = max(per.get("t_last_s", st["t_last_s"]), st["t_last_s"])
            if st.get("start_time_utc") is not None and src not in self._starts:
                self._starts[src] = st["start_time_utc"]
            if log.rejects.height:
                self._rejects.append(_relative(log.rejects, self.base_dir))
            self.stats["n_frames"] += log.frames.height

        def tag(frames: pl.DataFrame) -> pl.DataFrame:
            if frames.height > 1 and not frames["t_log_s"].is_sorted():
                frames = frames.sort("t_log_s", maintain_order=True)
            return frames.with_columns(pl.lit(src, pl.String).alias("source_file"))

        if sniff_can(p) == "mf4":
            log = read_frames(p)  # whole file, time-sorted (module doc)
            take(log)
            for i in range(0, log.frames.height, self.chunk_frames):
                yield tag(log.frames.slice(i, self.chunk_frames))
            return
        n = 0
        for log in iter_frames(p, chunk_bytes=self.chunk_bytes, chunk_records=self.chunk_frames):
            take(log)
            n += log.frames.height + log.rejects.height
            if log.frames.height:
                yield tag(log.frames)
        if n == 0:
            from mobility.errors import InputError

            raise InputError(p, f"no CAN frames in this {per.get('format', 'CAN')} file (empty or truncated)")

    def _merged(self) -> Iterator[pl.DataFrame]:
        """The files' chunks as one time-ordered stream (module doc)."""
        streams = [self._file_chunks(k) for k in range(len(self.paths))]
        if len(streams) == 1:
            yield from streams[0]
            return
        pending: list[pl.DataFrame | None] = [None] * len(streams)
        alive = [True] * len(streams)
        while True:
            for i, s in enumerate(streams):
                while alive[i] and (pending[i] is None or pending[i].height == 0):
                    nxt = next(s, None)
                    if nxt is None:
                        alive[i] = False
                    else:
                        pending[i] = nxt
            live = [i for i in range(len(streams)) if pending[i] is not None and pending[i].height]
            if not live:
                return
            open_ = [i for i in live if alive[i]]
            bound = min(float(pending[i]["t_log_s"][-1]) for i in open_) if open_ else float("inf")
            parts = []
            for i in live:
                f = pending[i]
                cut = int(f["t_log_s"].search_sorted(bound, side="right"))
                if cut:
                    parts.append(f.slice(0, cut))
                    pending[i] = f.slice(cut)
            out = pl.concat(parts) if len(parts) > 1 else parts[0]
            if len(parts) > 1:
                out = out.sort("t_log_s", maintain_order=True)
            yield out

    def signals(self) -> Iterator[pl.DataFrame]:
        """The decoded ``can_signals`` chunks (Categorical text columns), in decode order. Consume
        all of it; then ``rejects``, ``stats``, ``start_utc`` and ``index`` are complete."""
        for frames in self._merged():
            out = self.decoder.feed(frames)
            self.index.add(out.signals, out.blocks)
            if out.rejects.height:
                self._rejects.append(out.rejects)
            self.n_signals += out.signals.height
            if out.signals.height:
                yield out.signals
        dec = self.decoder.finish()
        self.stats["decode"] = {k: v for k, v in dec.items() if isinstance(v, int | float | str)}
        self.stats["decode_detail"] = dec
        self.rejects = pl.concat(self._rejects, how="diagonal_relaxed").select(
            [pl.col(c).cast(t) for c, t in REJECTS.items()]) if self._rejects else empty(REJECTS)
        self._rejects = []
        for p in self.paths:  # the first file (in the given order) whose header has a start time
            if self._source(p) in self._starts:
                self.start_utc = self._starts[self._source(p)]
                break


def _relative(df: pl.DataFrame, base) -> pl.DataFrame:
    if base is None or df.height == 0 or "source_file" not in df.columns:
        return df
    return df.with_columns(pl.col("source_file").str.strip_prefix(str(base).rstrip("/") + "/"))
