"""PEAK TRC (PCAN-View trace, any ``$FILEVERSION``): read by python-can's ``TRCReader`` (TRC files are
small exports). Times are offsets from ``$STARTTIME`` (``start_time_utc``, ``t0_epoch_s``)."""
from __future__ import annotations

import re
from collections.abc import Iterator
from pathlib import Path

from mobility.can.formats.base import NO, SIGNATURE, Chunk, Head, ReadOptions
from mobility.can.formats.pythoncan import iter_python_can

_RE_TRC = re.compile(rb"^;\$FILEVERSION=|^;\s+Start time:|^\s*\d+\)\s+\d+(\.\d+)?\s+", re.I)


def sniff(head: Head) -> int:
    """SIGNATURE for ``;$FILEVERSION`` among the first 50 lines, or a first line starting with ``;``
    and a TRC message line (``  1)  0.123 ...``) among the others."""
    lines = head.lines
    if not lines:
        return NO
    if any(ln.startswith(b";$FILEVERSION") for ln in lines[:50]) or (
        lines[0].startswith(b";") and any(_RE_TRC.match(ln) for ln in lines if not ln.startswith(b";"))
    ):
        return SIGNATURE
    return NO


def read(path: Path, source: str, opts: ReadOptions) -> Iterator[Chunk]:
    return iter_python_can(path, "trc", source)
