"""gzip handling for every CAN log format: a file is gzip when its content starts with gzip's magic
bytes (not by its name), and is then read through a decompressing file object with a bound on what
it may expand to, that keeps the readable part of a truncated stream (``mobility.compressed``)."""
from __future__ import annotations

import zlib
from pathlib import Path

from mobility.compressed import GZIP_MAGIC, is_gzip, open_input
from mobility.errors import InputError

__all__ = ["GZIP_MAGIC", "is_gzip", "open_log", "read_head"]


def open_log(path: Path):
    """Binary file object, gzip-decompressing (bounded) when the content is gzip."""
    return open_input(path)


def read_head(path: Path, n: int = 65536) -> bytes:
    """The first ``n`` (decompressed) bytes; empty when the file cannot be read or decompressed."""
    try:
        with open_log(path) as f:
            return f.read(n)
    except (OSError, EOFError, zlib.error, InputError):
        return b""
