"""gzip handling for every CAN log format: a file is gzip when its content starts with gzip's magic
bytes (not by its name), and is then read through a decompressing file object."""
from __future__ import annotations

import gzip
import zlib
from pathlib import Path

GZIP_MAGIC = b"\x1f\x8b"


def is_gzip(path: Path) -> bool:
    with open(path, "rb") as f:
        return f.read(2) == GZIP_MAGIC


def open_log(path: Path):
    """Binary file object, gzip-decompressing when the content is gzip."""
    return gzip.open(path, "rb") if is_gzip(path) else open(path, "rb")


def read_head(path: Path, n: int = 65536) -> bytes:
    """The first ``n`` (decompressed) bytes; empty when the file cannot be read or decompressed."""
    try:
        with open_log(path) as f:
            return f.read(n)
    except (OSError, EOFError, zlib.error):
        return b""
