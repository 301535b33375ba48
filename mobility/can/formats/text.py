"""Text CAN logs (candump, ASC, CSV): the file is split into lines by polars' CSV reader, chunk by
chunk (``chunk_bytes`` of text at a time, cut at line ends), and each chunk parsed with vectorised
polars string operations by the format's parser."""
from __future__ import annotations

import gzip
import io
import zlib
from collections.abc import Callable, Iterator
from pathlib import Path

import polars as pl

from mobility.can.formats.base import R_TRUNCATED, Chunk, empty_frames, make_rejects
from mobility.can.formats.gz import open_log
from mobility.errors import InputError

#: a text parser: (lines frame, first line number, source) -> (frames, rejects)
Parser = Callable[[pl.DataFrame, int, str], tuple[pl.DataFrame, pl.DataFrame]]


def lines_frame(buf: bytes) -> pl.DataFrame:
    """Split text into lines (one String column ``line``), natively: polars' CSV reader with a
    separator that does not occur in CAN logs. Empty lines are kept (as null) so that row index
    = line index."""
    if not buf:
        return pl.DataFrame(schema={"line": pl.String})
    return pl.read_csv(
        io.BytesIO(buf), has_header=False, separator="\x1f", quote_char=None, new_columns=["line"],
        schema={"line": pl.String}, encoding="utf8-lossy", truncate_ragged_lines=True,
    )


def numbered(lines: pl.DataFrame, line0: int) -> pl.DataFrame:
    """``lines`` with ``line_no``: the row index counted from ``line0`` (the chunk's first line)."""
    return lines.with_row_index("i").with_columns(line_no=pl.col("i").cast(pl.Int64) + line0).drop("i")


def split_rejects(g: pl.DataFrame, reason: pl.Expr, source: str) -> tuple[pl.DataFrame, pl.DataFrame]:
    """(rows of ``g`` without a ``reason``, the others as REJECTS rows: ``source``, their
    ``line_no``, the ``line`` cut at 200 characters and the reason)."""
    g = g.with_columns(reason=reason)
    return g.filter(pl.col("reason").is_null()), _rejects(g.filter(pl.col("reason").is_not_null()), source)


def _rejects(bad: pl.DataFrame, source: str) -> pl.DataFrame:
    """REJECTS rows of parsed lines that carry a ``reason``."""
    return bad.select(
        source_file=pl.lit(source), line_no="line_no", raw=pl.col("line").str.slice(0, 200), reason="reason")


#: a ``reason`` that is not a reject: `split_marked` hands those rows back whole (CAN FD lines,
#: parsed with their own layout)
MARK = "\x00second-layout"


def split_marked(g: pl.DataFrame, reason: pl.Expr, source: str) -> tuple[pl.DataFrame, pl.DataFrame, pl.DataFrame]:
    """`split_rejects` with a third table: the rows whose reason is ``MARK``, whole (every column of
    ``g``), for the parser to read with a second layout; they are not among the rejects. The split
    of the marked rows runs on the rejected rows only (few in a classic log)."""
    g = g.with_columns(reason=reason)
    bad = g.filter(pl.col("reason").is_not_null())
    marked = bad.filter(pl.col("reason") == MARK)
    if marked.height:
        bad = bad.filter(pl.col("reason") != MARK)
    return g.filter(pl.col("reason").is_null()), _rejects(bad, source), marked


def text_chunks(path: Path, chunk_bytes: int, notes: dict | None = None) -> Iterator[tuple[bytes, int]]:
    """(chunk, first line number) pieces of a text file, cut at line ends. A truncated gzip stream
    ends the text where it is cut; ``notes["truncated"]`` then says so and ``notes["next_line"]``
    is the number the next line would have had."""
    line0 = 1
    tail = b""
    with open_log(path) as f:
        while True:
            try:
                block = f.read(chunk_bytes)
            except (EOFError, zlib.error, gzip.BadGzipFile) as e:
                raise InputError(path, f"truncated or corrupt gzip stream ({e})") from e
            if not block:
                if notes is not None and getattr(f, "truncated", None):
                    notes["truncated"] = f.truncated
                    notes["next_line"] = line0 + (1 if tail else 0)
                break
            block = tail + block
            cut = block.rfind(b"\n")
            if cut < 0:
                tail = block
                continue
            piece, tail = block[: cut + 1], block[cut + 1:]
            yield piece, line0
            line0 += piece.count(b"\n")
    if tail:
        yield tail, line0


def iter_text(path: Path, source: str, chunk_bytes: int, parse: Parser, info: dict | None = None) -> Iterator[Chunk]:
    """``parse`` applied to each chunk of lines of a text log; ``info`` goes with every chunk."""
    info = info if info is not None else {}
    notes: dict = {}
    for buf, line0 in text_chunks(path, chunk_bytes, notes):
        fr, rj = parse(lines_frame(buf), line0, source)
        yield fr, rj, info
    if notes.get("truncated"):  # said and counted: one reject where the text stops
        yield (empty_frames(), make_rejects(source, [notes["next_line"]], [notes["truncated"]], R_TRUNCATED),
               {**info, "warning": notes["truncated"]})
