"""Opening NMEA logs (plain or gzip, by content), reading them in chunks of whole lines, reading
byte ranges back, and the argument checks shared by the readers."""
from __future__ import annotations

import gzip
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from mobility.errors import InputError


def open_log(path: Path):
    """Binary file object of ``path``, gzip-decompressing when its first two bytes are gzip's magic."""
    with open(path, "rb") as f:
        magic = f.read(2)
    return gzip.open(path, "rb") if magic == b"\x1f\x8b" else open(path, "rb")


def iter_chunks(path: Path, chunk_lines: int) -> Iterator[bytes]:
    """Yield blocks of whole lines (at most ``chunk_lines`` lines each)."""
    block = int(min(max(chunk_lines * 64, 1 << 16), 1 << 26))
    buf = b""
    with open_log(path) as f:
        while True:
            data = f.read(block)
            if not data:
                break
            buf = buf + data if buf else data
            arr = np.frombuffer(buf, dtype=np.uint8)
            nl = np.flatnonzero(arr == 10)
            start = 0
            k = chunk_lines - 1
            while k < len(nl):
                cut = int(nl[k]) + 1
                yield buf[start:cut]
                start = cut
                k += chunk_lines
            if start:
                buf = buf[start:]
    if buf:
        yield buf


class SpanReader:
    """Reads byte ranges of a file (gzip: of its decompressed text) for the rejects of dropped epochs."""

    def __init__(self, path: Path):
        self.path, self.f = path, None

    def read(self, lo: int, hi: int) -> bytes:
        if self.f is None:
            self.f = open_log(self.path)
        self.f.seek(lo)
        return self.f.read(hi - lo)

    def close(self) -> None:
        if self.f is not None:
            self.f.close()
            self.f = None


def check_args(paths, chunk_lines) -> list:
    """``paths`` as a list (one path allowed); ``ValueError`` for ``chunk_lines`` < 1."""
    if isinstance(paths, (str, Path)):
        paths = [paths]
    if chunk_lines < 1:
        raise ValueError("chunk_lines must be >= 1")
    return list(paths)


def check_file(p) -> Path:
    """``p`` as a Path; ``InputError`` when it is not an existing regular file."""
    path = Path(p)
    if not path.is_file():
        raise InputError(str(p), "no such file" if not path.exists() else "not a regular file")
    return path
