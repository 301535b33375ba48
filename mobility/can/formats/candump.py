"""candump ``.log`` (Linux can-utils, ``candump -l``): ``(1436509052.249713) vcan0 44D#0000000000000000``.
Timestamps are absolute epoch seconds; ``channel`` is the interface name.

Two parsers give the same frames: `parse_buffer` reads the lines that have candump's own layout
(``(secs.frac) channel ID#HEX``, optional `` R``/`` T`` flag; the timestamp and channel as wide as
on the chunk's first line) straight from the bytes with numpy (a few passes over the chunk, no
per-line objects); every other line (other spacing, remote/FD/error frames, odd content) goes
through `parse`, the general polars parser, which validates every field and rejects what fails.
Timestamps are exact: the digits are read as one integer N < 2**53 and divided once by 10**d,
which IEEE rounds correctly - the same double as parsing the decimal text."""
from __future__ import annotations

import re
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import polars as pl

from mobility.can.formats.base import (
    BODY,
    FRAMES,
    NO,
    R_ERROR,
    R_FD,
    R_REMOTE,
    Chunk,
    Head,
    ReadOptions,
    binary_from_matrix,
    empty_rejects,
)
from mobility.can.formats.text import lines_frame, text_chunks

_RE_CANDUMP = re.compile(rb"^\s*\(\d+(?:\.\d+)?\)\s+\S+\s+[0-9A-Fa-f]{1,8}#")


def sniff(head: Head) -> int:
    """BODY when at least half of the first non-comment lines are candump frame lines."""
    body = head.body
    if body and sum(1 for ln in body if _RE_CANDUMP.match(ln)) >= max(1, len(body) // 2):
        return BODY
    return NO


def read(path: Path, source: str, opts: ReadOptions) -> Iterator[Chunk]:
    for buf, line0 in text_chunks(path, opts.chunk_bytes):
        fr, rj = parse_buffer(buf, line0, source)
        yield fr, rj, {}


_NIBBLE = np.full(256, 255, np.uint8)
for _i, _c in enumerate(b"0123456789abcdef"):
    _NIBBLE[_c] = _i
for _i, _c in enumerate(b"ABCDEF"):
    _NIBBLE[_c] = 10 + _i
_DIGIT = np.full(256, 255, np.uint8)
_DIGIT[48:58] = np.arange(10, dtype=np.uint8)


def _layout(line: bytes) -> tuple[int, int, int] | None:
    """(position of ')', of '.', channel width) of a canonical first line, or None."""
    if not line.startswith(b"("):
        return None
    k = line.find(b")")
    dot = line.find(b".", 0, k)
    sp = line.find(b" ", k + 2)
    if k < 2 or line[k + 1: k + 2] != b" " or sp < 0:
        return None
    width = sp - (k + 2)
    if not 0 < width <= 8 or not 0 < k - 1 - (1 if dot > 0 else 0) <= 17:
        return None
    return k, dot, width


def parse_buffer(buf: bytes, line0: int, source: str) -> tuple[pl.DataFrame, pl.DataFrame]:
    """Frames and rejects of a chunk of candump text (complete lines; ``line0`` = number of its
    first line): the canonical lines by numpy (module doc), the others by `parse`."""
    a = np.frombuffer(buf, dtype=np.uint8)
    size = a.size
    if size == 0:
        return parse(lines_frame(b""), line0, source)
    nl = np.flatnonzero(a == 10)
    ends = nl if buf.endswith(b"\n") else np.append(nl, size)
    starts = np.empty(len(ends), dtype=np.int64)
    starts[0] = 0
    starts[1:] = ends[:-1] + 1
    e = ends.astype(np.int64)
    nonempty = e > starts
    e = e - (nonempty & (a[np.maximum(e - 1, 0)] == 13))  # CR LF
    nonempty = e > starts
    if not nonempty.any():
        return parse(lines_frame(buf), line0, source)
    first = int(np.argmax(nonempty))
    lay = _layout(bytes(buf[starts[first]: e[first]]))
    if lay is None:
        return parse(lines_frame(buf), line0, source)
    k, dot, width = lay
    c_id = k + 3 + width  # column of the id: "(" ts ")" " " channel " "
    wide = c_id + 9 + 16 + 2
    # every line's first `wide` bytes as one row (a row gather of a sliding-window view); bytes
    # past a line's end belong to the next line and are masked. The last lines of the chunk
    # (closer than `wide` to its end) take the general parser.
    fits = starts + wide <= size
    rows = np.lib.stride_tricks.sliding_window_view(a, wide)[starts[fits]] if size >= wide else np.zeros((0, wide), np.uint8)
    sel = np.flatnonzero(fits)
    starts_f, e_f = starts[sel], e[sel]
    length = e_f - starts_f
    ok = nonempty[sel] & (length >= c_id + 5) & (rows[:, 0] == 40) & (rows[:, k] == 41) & (rows[:, k + 1] == 32) \
        & (rows[:, k + 2 + width] == 32)
    # timestamp: the digits at the first line's positions, as one integer, / 10**decimals
    num = np.zeros(len(rows), np.int64)
    digits_ok = np.ones(len(rows), bool)
    for lo, hi in ((1, dot), (dot + 1, k)) if dot > 0 else ((1, k),):
        dig = _DIGIT[rows[:, lo:hi]]
        digits_ok &= (dig != 255).all(axis=1)
        for j in range(hi - lo):
            num = num * 10 + dig[:, j]
    ok &= digits_ok
    if dot > 0:
        ok &= rows[:, dot] == 46
    ok &= num < (1 << 53)
    t = num / float(10 ** ((k - 1 - dot) if dot > 0 else 0))
    # channel: printable, no space
    ch = rows[:, k + 2: k + 2 + width]
    ok &= ((ch > 32) & (ch < 127)).all(axis=1)
    # id: 3 hex digits (standard) or 8 (extended), then '#'
    ext = rows[:, c_id + 8] == 35
    std = (rows[:, c_id + 3] == 35) & ~ext
    ok &= ext | std
    idn = _NIBBLE[rows[:, c_id: c_id + 8]]
    std_ok = (idn[:, :3] != 255).all(axis=1)
    ext_ok = (idn != 255).all(axis=1)
    ok &= np.where(ext, ext_ok, std_ok)
    idn = idn.astype(np.uint32)
    rid_std = (idn[:, 0] << 8) | (idn[:, 1] << 4) | idn[:, 2]
    rid_ext = rid_std
    for j in range(3, 8):
        rid_ext = (rid_ext << 4) | idn[:, j]
    rid = np.where(ext, rid_ext, rid_std)
    ok &= ~(ext & ((rid & 0x20000000) != 0))  # error frames: the general parser names them
    # data: hex pairs up to the end, or up to a final " R"/" T" flag
    d0 = np.where(ext, c_id + 9, c_id + 4)
    tail2 = a[np.maximum(e_f - 2, 0)]
    tail1 = a[np.maximum(e_f - 1, 0)]
    flag = (length - 2 >= d0) & (tail2 == 32) & np.isin(tail1, np.frombuffer(b"RrTt", np.uint8))
    m = length - d0 - 2 * flag
    ok &= (m >= 0) & (m <= 16) & (m % 2 == 0)
    dhex = np.where(ext[:, None], rows[:, c_id + 9: c_id + 25], rows[:, c_id + 4: c_id + 20])
    dn = _NIBBLE[dhex]
    in_d = np.arange(16)[None, :] < m[:, None]
    ok &= ((dn != 255) | ~in_d).all(axis=1)
    okl = np.zeros(len(starts), bool)
    okl[sel] = ok
    good_r = np.flatnonzero(ok)  # rows of `rows`
    good = sel[good_r]  # lines of the chunk
    slow = np.flatnonzero(~okl & nonempty)
    if good.size < slow.size:  # not a canonical log: the general parser, whole chunk
        return parse(lines_frame(buf), line0, source)
    dn = np.where(in_d[good_r], dn[good_r], 0)
    mat = (dn[:, 0::2] << 4 | dn[:, 1::2]).astype(np.uint8)
    nbytes = (m[good_r] // 2).astype(np.int64)
    chw = np.zeros((len(good), 8), np.uint8)
    chw[:, :width] = ch[good_r]
    ucode, cinv = np.unique(chw.view("<u8").ravel(), return_inverse=True)
    names = [int(c).to_bytes(8, "little")[:width].decode("ascii") for c in ucode.tolist()]
    frames = pl.DataFrame({
        "t_log_s": pl.Series(t[good_r], dtype=pl.Float64),
        "channel": pl.Series(names, dtype=pl.String).gather(cinv),
        "frame_id": pl.Series(rid[good_r] & 0x1FFFFFFF, dtype=pl.UInt32),
        "is_extended": pl.Series(ext[good_r], dtype=pl.Boolean),
        "dlc": pl.Series(nbytes.astype(np.uint8), dtype=pl.UInt8),
        "data": binary_from_matrix(mat, nbytes),
        "line_no": pl.Series(line0 + good, dtype=pl.Int64),
    })
    if slow.size == 0:
        return frames, empty_rejects()
    text = [bytes(buf[starts[i]: e[i]]).decode("utf-8", "replace") for i in slow.tolist()]
    sfr, srj = parse(pl.DataFrame({"line": text, "line_no": line0 + slow}, schema={"line": pl.String, "line_no": pl.Int64}),
                     line0, source)
    sfr = sfr.select([pl.col(c).cast(t_) for c, t_ in FRAMES.items()])
    return pl.concat([frames, sfr]).sort("line_no", maintain_order=True), srj


_CD_RE = r"^\s*\((\d+(?:\.\d+)?)\)\s+(\S+)\s+([0-9A-Fa-f]{1,8})#(\S*)(?:\s+[RrTt])?\s*$"


def parse(lines: pl.DataFrame, line0: int, source: str) -> tuple[pl.DataFrame, pl.DataFrame]:
    """General candump parser (polars): split on single spaces and '#', validate every field;
    lines that fail (other spacing, odd content) go through the full regex, and what still fails
    is a reject. ``lines`` has a ``line`` column, and ``line_no`` (else row index + line0)."""
    df = lines
    if "line_no" not in df.columns:
        df = lines.with_row_index("i").with_columns(line_no=pl.col("i").cast(pl.Int64) + line0).drop("i")
    df = df.filter(pl.col("line").is_not_null() & (pl.col("line").str.len_bytes() > 0))
    sp = df.with_columns(pl.col("line").str.splitn(" ", 4).struct.rename_fields(
        ["tsf", "channel", "frame", "field_3"]).alias("s")).unnest("s")
    sp = sp.with_columns(pl.col("frame").str.splitn("#", 2).struct.rename_fields(["idh", "rest"]).alias("h")).unnest("h")
    fast_ok = (
        pl.col("tsf").str.starts_with("(") & pl.col("tsf").str.ends_with(")")
        & pl.col("channel").is_not_null() & pl.col("idh").is_not_null() & pl.col("rest").is_not_null()
        & (pl.col("field_3").is_null() | pl.col("field_3").is_in(["R", "T", "r", "t"]))
    )
    sp = sp.with_columns(
        ts=pl.col("tsf").str.slice(1, pl.col("tsf").str.len_bytes() - 2).cast(pl.Float64, strict=False),
        rid=pl.col("idh").str.to_integer(base=16, strict=False),
    )
    fast_ok = fast_ok & pl.col("ts").is_not_null() & pl.col("rid").is_not_null() & (pl.col("idh").str.len_bytes() <= 8)
    sp = sp.with_columns(fast=fast_ok)
    fast = sp.filter("fast").select("line", "line_no", "ts", "channel", "idh", "rid", "rest")
    slow = sp.filter(~pl.col("fast")).select("line", "line_no")
    slow = slow.filter(pl.col("line").str.strip_chars().str.len_bytes() > 0)  # blank lines: skipped
    if slow.height:
        g = slow.with_columns(pl.col("line").str.extract_groups(_CD_RE).alias("g")).unnest("g")
        g = g.rename({"1": "tsx", "2": "channel", "3": "idh", "4": "rest"}).with_columns(
            ts=pl.col("tsx").cast(pl.Float64, strict=False), rid=pl.col("idh").str.to_integer(base=16, strict=False))
        fast = pl.concat([fast, g.select(fast.columns)]).sort("line_no")
    g = fast.with_columns(is_ext=pl.col("idh").str.len_bytes() > 3, data=pl.col("rest").str.decode("hex", strict=False))
    reason = (
        pl.when(pl.col("ts").is_null() | pl.col("rid").is_null()).then(pl.lit("unparsed candump line"))
        .when(pl.col("rest").str.starts_with("#")).then(pl.lit(R_FD))
        .when(pl.col("rest").str.starts_with("R") | pl.col("rest").str.starts_with("r")).then(pl.lit(R_REMOTE))
        .when(pl.col("is_ext") & ((pl.col("rid") & 0x20000000) != 0)).then(pl.lit(R_ERROR))
        .when(pl.col("data").is_null() | (pl.col("data").bin.size() > 8))
        .then(pl.lit("bad data field (not hex, odd digits or more than 8 bytes)"))
        .otherwise(None)
    )
    g = g.with_columns(reason=reason)
    bad = g.filter(pl.col("reason").is_not_null())
    good = g.filter(pl.col("reason").is_null())
    frames = good.select(
        t_log_s=pl.col("ts"),
        channel=pl.col("channel"),
        frame_id=(pl.col("rid") & 0x1FFFFFFF).cast(pl.UInt32),
        is_extended=pl.col("is_ext"),
        dlc=pl.col("data").bin.size().cast(pl.UInt8),
        data=pl.col("data"),
        line_no=pl.col("line_no"),
    )
    rej = bad.select(
        source_file=pl.lit(source), line_no="line_no", raw=pl.col("line").str.slice(0, 200), reason="reason"
    )
    return frames, rej
