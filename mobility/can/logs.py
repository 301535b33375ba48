"""Decoding a set of CAN logs at once (a mission's, or the ``mobility can`` command's files).

``decode_logs(paths, dbcs, base_dir)`` reads every file (``read_frames``), tags its frames with
``source_file``, concatenates them and sorts by ``t_log_s`` (logger time), decodes them in one pass
(``decode``: J1939 transport sessions and OBD-II request/response pairs may span files), and lists
every frame no DBC message, OBD-II PID or J1939 group decoded as a reject
(``undecoded_rejects``), so that decoded and rejected frames add up to every frame of the logs.
"""
from __future__ import annotations

import datetime as dt
from dataclasses import dataclass, field
from pathlib import Path

import polars as pl

from mobility.can.decoder import decode
from mobility.can.formats import read_frames
from mobility.errors import InputError
from mobility.schemas import CAN_SIGNALS, REJECTS, empty

R_UNDECODED = "not decoded: no DBC message for id"
"""Start of the reject reason of a frame that nothing decoded (followed by the id, e.g. ``0x123x``)."""


@dataclass
class DecodedLogs:
    """What ``decode_logs`` returns.

    ``signals``: ``can_signals`` rows (as ``decode`` groups them: by message and signal, each in
    time order). ``rejects``: REJECTS rows of the readers (FD/remote/error frames, bad lines), of the
    decoder (short frames, unknown multiplexer values) and of undecoded frames, in that order.
    ``stats``: ``files``, ``n_frames``, ``per_file`` (each file's reader stats, scalars only) and
    ``decode`` (the decoder's scalar stats). ``start_utc``: the first file's header start time that
    has one (MF4/BLF/TRC/ASC), else None."""

    signals: pl.DataFrame
    rejects: pl.DataFrame
    stats: dict = field(default_factory=dict)
    start_utc: dt.datetime | None = None


def decode_logs(paths, dbcs, base_dir: str | Path | None = None) -> DecodedLogs:
    """Read and decode the CAN logs ``paths`` with the databases ``dbcs`` (``load_dbcs``; OBD-II and
    J1939 built-ins always apply). ``source_file`` of frames and rejects is each path relative to
    ``base_dir`` when given (a mission folder: the same tables from any landing path), else the path
    as given. Raises ``InputError`` for an unreadable or unrecognised file."""
    paths = [Path(p) for p in paths]
    stats: dict = {"files": len(paths), "n_frames": 0, "per_file": {}}
    if not paths:
        return DecodedLogs(empty(CAN_SIGNALS), empty(REJECTS), stats)
    frames_parts, rejects_parts = [], []
    start_utc = None
    seen: list[tuple[str, pl.Series]] = []
    for p in paths:
        src = str(p.relative_to(base_dir)) if base_dir is not None else str(p)
        log = read_frames(p)
        _refuse_copies(p, log.frames, seen, src)
        frames_parts.append(log.frames.with_columns(pl.lit(src).alias("source_file")))
        rejects_parts.append(_relative_sources(log.rejects, base_dir))
        stats["n_frames"] += log.frames.height
        stats["per_file"][src] = {k: v for k, v in log.stats.items() if isinstance(v, int | float | str)}
        if start_utc is None and log.stats.get("start_time_utc") is not None:
            start_utc = log.stats["start_time_utc"]
    frames = pl.concat(frames_parts, how="vertical_relaxed").sort("t_log_s")
    dec = decode(frames, dbcs)
    stats["decode"] = {k: v for k, v in dec.stats.items() if isinstance(v, int | float | str)}
    rejects = pl.concat(rejects_parts + ([dec.rejects] if dec.rejects is not None else [])
                        + [undecoded_rejects(frames, dec.stats)], how="diagonal_relaxed")
    return DecodedLogs(dec.signals, rejects, stats, start_utc)


def _refuse_copies(path: Path, frames: pl.DataFrame, seen: list, src: str) -> None:
    """Refuse a CAN log that repeats another of the set (a copied file, a log and a part of it):
    read twice, every one of its frames would count twice in ``can_signals``, with no column to
    tell the copies apart. Frames are the same when time, channel, id and data are; a log is a
    copy when at least half of the smaller one's distinct frames are in the other."""
    if frames.height == 0:
        return
    key = frames.select("t_log_s", "channel", "frame_id", "data").hash_rows(seed=17).unique()
    for other, okey in seen:
        dup = int(key.is_in(okey).sum())
        if dup and dup >= 0.5 * min(key.len(), okey.len()):
            raise InputError(path, f"{dup} of its {key.len()} distinct CAN frames (time, channel, id, "
                             f"data) are also in {other}: the same log twice; remove one copy (read "
                             "twice it would double can_signals)")
    seen.append((src, key))


def _relative_sources(df: pl.DataFrame, base: str | Path | None) -> pl.DataFrame:
    if base is None or df.height == 0 or "source_file" not in df.columns:
        return df
    return df.with_columns(pl.col("source_file").str.strip_prefix(str(base).rstrip("/") + "/"))


def undecoded_rejects(frames: pl.DataFrame, dec_stats: dict) -> pl.DataFrame:
    """CAN frames that no DBC message (nor OBD-II, nor J1939 transport) decoded, as rejects, one
    row per frame (its line or frame index, ``id#bytes``, the reason ``R_UNDECODED`` + id), so that
    decoded and rejected frames add up to every frame of the log (CONTRACT §4). ``dec_stats``: the
    stats of ``decode(frames, ...)``. Vectorised: no Python per frame."""
    und = dec_stats.get("undecoded_ids") or {}
    if not und or frames.height == 0:
        return empty(REJECTS)
    keys = pl.DataFrame({"_k": list(und)})
    ids = frames.select(pl.col("frame_id").unique())
    ids = ids.with_columns(pl.Series("_hex", [f"{x:X}" for x in ids["frame_id"].to_list()]))
    f = frames.join(ids, on="frame_id", how="left").with_columns(
        pl.format("0x{}{}", pl.col("_hex"),
                  pl.when(pl.col("is_extended")).then(pl.lit("x")).otherwise(pl.lit(""))).alias("_k"))
    if "source_file" not in f.columns:
        f = f.with_columns(pl.lit("").alias("source_file"))
    if "line_no" not in f.columns:
        f = f.with_row_index("line_no", offset=1)
    g = f.join(keys, on="_k", how="semi")
    return g.select(
        pl.col("source_file").cast(pl.String),
        pl.col("line_no").cast(pl.Int64),
        pl.format("{}#{}", pl.col("_hex"), pl.col("data").bin.encode("hex").str.to_uppercase())
        .str.slice(0, 200).alias("raw"),
        pl.format(R_UNDECODED + " {}", pl.col("_k")).alias("reason"),
    )
