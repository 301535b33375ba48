"""Line validation of a chunk of NMEA text, with numpy over the chunk's bytes (no Python loop per
sentence): line bounds, control/NUL bytes, ``$`` and ``*`` counts, XOR checksum and address, each a
whole-chunk comparison plus a segmented reduction (``ufunc.reduceat``) per line. Only anomalous
lines (several or misplaced ``*``, lines of 255 bytes or more) are looked at one by one."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

_HEX = np.full(256, -1, dtype=np.int16)
for _i, _c in enumerate(b"0123456789ABCDEF"):
    _HEX[_c] = _i
for _i, _c in enumerate(b"abcdef"):
    _HEX[_c] = 10 + _i
_ADDR_OK = np.zeros(256, dtype=bool)
_ADDR_OK[list(b"ABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789")] = True

REASONS = {
    1: "header/comment line", 2: "NUL bytes", 3: "binary garbage (non-ASCII/control bytes)",
    4: "not an NMEA sentence", 5: "run-together sentences", 6: "no checksum",
    7: "cut-off sentence or malformed checksum", 8: "bad checksum", 9: "malformed address field",
    10: "empty line",
}
"""Reject reason of each line code of ``Lines.reason`` (0 = good sentence)."""


@dataclass
class Lines:
    """Per line of a chunk (numpy arrays, one entry per line): ``starts``/``ends`` the sentence's
    byte range (leading CRs and space and trailing CR/spaces stripped), ``star`` its last ``*`` (-1: none),
    ``reason`` the code of ``REASONS`` (0 = good), ``proprietary`` (``$P...``), ``line_begin``/
    ``line_end`` the whole line's byte range (without the newline)."""

    starts: np.ndarray
    ends: np.ndarray
    star: np.ndarray
    reason: np.ndarray
    proprietary: np.ndarray
    line_begin: np.ndarray
    line_end: np.ndarray


def seg_reduce(ufunc, m: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """``ufunc`` (add / bitwise_or / bitwise_xor) reduced over ``m[lo:hi]`` for every line, in uint8
    (``m`` has one padding byte so that ``hi`` may equal the chunk length); 0 for empty ranges. Sums
    wrap at 256: callers recount lines of 255 bytes or more exactly."""
    if not len(lo):
        return np.zeros(0, np.uint8)
    idx = np.empty(2 * len(lo), np.int64)
    idx[0::2] = lo
    idx[1::2] = hi
    out = ufunc.reduceat(m, idx, dtype=np.uint8)[0::2]
    out[hi <= lo] = 0
    return out


def classify(chunk: bytes, allow_no_checksum: bool) -> Lines:
    """Validate every line of ``chunk``: its bounds and a reason code (0 = good sentence)."""
    a = np.frombuffer(chunk, dtype=np.uint8)
    n = len(a)
    ap = np.concatenate((a, np.zeros(1, np.uint8)))         # padded: index n is valid
    ctrl = (ap - np.uint8(32)) > 94                           # < 32 or > 126 (and the pad byte)
    cpos = np.flatnonzero(ctrl[:n])
    line_begin, line_end, starts, ends = _line_bounds(a, ap, cpos)
    length = ends - starts
    n_bad, n_nul = _control_bytes(a, ap, cpos, starts, ends)
    n_dollar, n_star = _marker_counts(chunk, ap, starts, ends, length)
    star, has_star, tail_ok, ck_ok = _checksum(chunk, ap, starts, ends, n_star)
    first = ap[starts]
    addr_ok = _address_ok(ap, starts, ends, length, has_star, star)
    proprietary = (first == 36) & (ap[np.minimum(starts + 1, n)] == 80)

    r = np.zeros(len(starts), dtype=np.int8)
    # order matters: the first matching reason is kept (assign in reverse priority)
    r[~ck_ok & tail_ok] = 8                                   # bad checksum
    r[has_star & ~tail_ok] = 7                                # cut off / malformed checksum
    r[~has_star] = 0 if allow_no_checksum else 6              # no checksum
    r[(n_star > 1)] = 7
    r[~addr_ok & ~proprietary & (first == 36)] = 9            # malformed address
    r[n_dollar > 1] = 5                                       # run-together sentences
    r[(first != 36)] = 4                                      # not a sentence
    r[n_bad > 0] = 3                                          # binary garbage
    r[n_nul > 0] = 2                                          # NUL bytes
    r[(first == 35)] = 1                                      # '#' header
    r[length == 0] = 10                                       # empty line
    return Lines(starts, ends, star, r, proprietary, line_begin, line_end)


def _line_bounds(a: np.ndarray, ap: np.ndarray, cpos: np.ndarray):
    """(line_begin, line_end, starts, ends): each line's byte range, and the same with trailing CR /
    spaces (up to three) and one leading space stripped. ``cpos``: positions of control bytes."""
    n = len(a)
    nl = cpos[a[cpos] == 10]
    line_begin = np.concatenate(([0], nl + 1))
    line_end = np.concatenate((nl, [n]))
    if n and a[-1] == 10:           # chunk ends with a newline: no trailing partial line
        line_begin, line_end = line_begin[:-1], line_end[:-1]
    starts, ends = line_begin, line_end
    # strip trailing CR / spaces (up to three: "\r", " \r", "\r\r", ...)
    for _ in range(3):
        m = (ends > starts) & np.isin(ap[np.maximum(ends - 1, 0)], (13, 32))
        ends = ends - m
    # strip leading CRs (LF+CR line ends: "...*hh\n\r$GPGGA...") and one leading space
    for _ in range(2):
        starts = starts + ((ends > starts) & (ap[starts] == 13))
    starts = starts + ((ends > starts) & (ap[starts] == 32))
    return line_begin, line_end, starts, ends


def _control_bytes(a, ap, cpos, starts, ends):
    """Per line: (any control/non-ASCII byte other than tab/newline, any NUL byte), as uint8 flags."""
    n = len(a)
    cbad = cpos[(a[cpos] != 10) & (a[cpos] != 9)]
    if not len(cbad):
        z = np.zeros(len(starts), np.uint8)
        return z, z
    bad = np.zeros(n + 1, np.uint8)
    bad[cbad] = 1
    n_bad = seg_reduce(np.bitwise_or, bad, starts, ends)
    nul = (ap == 0).view(np.uint8)
    n_nul = seg_reduce(np.bitwise_or, nul, starts, ends) if nul[:n].any() else np.zeros(len(starts), np.uint8)
    return n_bad, n_nul


def _marker_counts(chunk, ap, starts, ends, length):
    """Per line: number of ``$`` and of ``*`` (exact also for lines of 255 bytes or more)."""
    n_dollar = seg_reduce(np.add, (ap == 36).view(np.uint8), starts, ends).astype(np.int64)
    n_star = seg_reduce(np.add, (ap == 42).view(np.uint8), starts, ends).astype(np.int64)
    for i in np.flatnonzero(length >= 255).tolist():
        s, e = int(starts[i]), int(ends[i])
        n_dollar[i] = chunk.count(b"$", s, e)
        n_star[i] = chunk.count(b"*", s, e)
    return n_dollar, n_star


def _checksum(chunk, ap, starts, ends, n_star):
    """Per line: (position of the last ``*`` or -1, has a ``*``, ``*hh`` with two hex digits ends the
    line, and the XOR of the bytes between ``$`` and ``*`` equals ``hh``)."""
    n = len(ap) - 1
    # last '*' of each line: at ends-3 for well-formed sentences, else looked up line by line
    e3 = ends - 3
    at3 = (e3 >= starts) & (ap[np.maximum(e3, 0)] == 42)
    star = np.where((n_star == 1) & at3, e3, -1)
    for i in np.flatnonzero((n_star >= 1) & ~((n_star == 1) & at3)).tolist():
        star[i] = chunk.rfind(b"*", int(starts[i]), int(ends[i]))
    has_star = star > starts
    xsum = np.zeros(len(starts), np.int64)
    hs = np.flatnonzero(has_star)
    if len(hs):
        xsum[hs] = seg_reduce(np.bitwise_xor, ap, starts[hs] + 1, star[hs])
    h1 = _HEX[ap[np.minimum(star + 1, n)]]
    h2 = _HEX[ap[np.minimum(star + 2, n)]]
    tail_ok = has_star & (ends - star == 3) & (h1 >= 0) & (h2 >= 0)
    ck_ok = tail_ok & ((h1.astype(np.int64) * 16 + h2) == xsum)
    return star, has_star, tail_ok, ck_ok


def _address_ok(ap, starts, ends, length, has_star, star):
    """Per line: the address is 5 upper-case alphanumerics after ``$``, then ``,``."""
    n = len(ap) - 1
    body_end = np.where(has_star, star, ends)
    addr_ok = length >= 7
    for k in range(1, 6):
        addr_ok &= (starts + k < body_end) & _ADDR_OK[ap[np.minimum(starts + k, n)]]
    addr_ok &= (starts + 6 < body_end) & (ap[np.minimum(starts + 6, n)] == 44)
    return addr_ok
