"""Opening NMEA logs (plain or gzip, by content), reading them in chunks of whole lines, reading
byte ranges back, and the argument checks shared by the readers."""
from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np

from mobility.compressed import open_input
from mobility.errors import InputError


class _CrAsLf:
    """A binary file object whose CR bytes read as LF: for logs that end their lines with CR alone
    (old Macintosh convention, some serial loggers). Byte for byte, so offsets are unchanged."""

    def __init__(self, f):
        self.f = f

    def read(self, n: int = -1) -> bytes:
        return self.f.read(n).replace(b"\r", b"\n")

    def seek(self, pos: int, whence: int = 0) -> int:
        return self.f.seek(pos, whence)

    def tell(self) -> int:
        return self.f.tell()

    @property
    def truncated(self):
        return getattr(self.f, "truncated", None)

    def close(self) -> None:
        self.f.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def open_log(path: Path):
    """Binary file object of ``path``: gzip-decompressing when its content is gzip (with the bound on
    what it may expand to, and the readable part of a truncated stream: ``mobility.compressed``);
    a log whose first 64 KiB hold CR but no LF (CR-only line ends) reads its CRs as LFs."""
    f = open_input(path)
    try:
        head = f.read(1 << 16)
        f.seek(0)
    except BaseException:
        f.close()
        raise
    return _CrAsLf(f) if b"\r" in head and b"\n" not in head else f


def iter_chunks(path: Path, chunk_lines: int, notes: dict | None = None) -> Iterator[bytes]:
    """Yield blocks of whole lines (at most ``chunk_lines`` lines each). A truncated gzip stream
    ends the text where it is cut; ``notes["truncated"]`` then says so."""
    block = int(min(max(chunk_lines * 64, 1 << 16), 1 << 26))
    buf = b""
    with open_log(path) as f:
        while True:
            data = f.read(block)
            if not data:
                if notes is not None and getattr(f, "truncated", None):
                    notes["truncated"] = f.truncated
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
