"""Field parsing of NMEA sentences: each sentence type's fields (split into String columns ``c<i>``
by one ``pl.read_csv`` over a chunk) converted to typed columns with polars expressions; the time of
day is read straight from the bytes when it has the usual ``hhmmss[.f]`` form."""
from __future__ import annotations

import numpy as np
import polars as pl

KNOT_MPS = 1852.0 / 3600.0
"""One knot in m/s (international nautical mile 1852 m per hour)."""


def _f(i: int) -> pl.Expr:
    return pl.col(f"c{i}")


def _num(i: int) -> pl.Expr:
    return _f(i).cast(pl.Float64, strict=False)


def _tod(i: int) -> pl.Expr:
    s = _f(i)
    hh = s.str.slice(0, 2).cast(pl.Int64, strict=False)
    mm = s.str.slice(2, 2).cast(pl.Int64, strict=False)
    ss = s.str.slice(4).cast(pl.Float64, strict=False)
    ok = (s.str.len_bytes() >= 6) & (hh < 24) & (mm < 60) & (ss < 61) & (ss >= 0)
    us = hh * 3_600_000_000 + mm * 60_000_000 + (ss * 1e6).round().cast(pl.Int64)
    return pl.when(ok).then(us).otherwise(None)


def _latlon(i: int, hemi: int, neg: str) -> pl.Expr:
    v = _num(i)
    deg = (v / 100).floor()
    val = deg + (v - deg * 100) / 60.0
    return pl.when(_f(hemi) == neg).then(-val).otherwise(val)


def _ok(cond: pl.Expr, value: pl.Expr) -> pl.Expr:
    """``value`` where the sentence says it has a fix, else null (no 0,0 positions from no-fix)."""
    return pl.when(cond).then(value)


def _date_ddmmyy(i: int) -> pl.Expr:
    s = _f(i)
    yy = s.str.slice(4, 2).cast(pl.Int32, strict=False)
    year = pl.when(yy < 80).then(yy + 2000).otherwise(yy + 1900).cast(pl.String)
    txt = pl.concat_str([year, pl.lit("-"), s.str.slice(2, 2), pl.lit("-"), s.str.slice(0, 2)])
    return pl.when(s.str.len_bytes() == 6).then(txt.str.to_date("%Y-%m-%d", strict=False))


# fields (comma-separated, 0 = address) each sentence type's parser reads
FIELDS = {"GGA": (1, 2, 3, 4, 5, 6, 7, 8, 9, 11), "GNS": (1, 2, 3, 4, 5, 6, 7, 8, 9, 10),
           "RMC": (1, 2, 3, 4, 5, 6, 7, 8, 9, 12), "GLL": (1, 2, 3, 4, 5, 6), "VTG": (1, 5, 7, 9),
           "GSA": (2, 15, 16, 17), "ZDA": (1, 2, 3, 4)}


def type_exprs(st: str) -> dict[str, pl.Expr]:
    """Typed columns of sentences of type ``st`` from the field columns ``c<i>`` (String)."""
    return _TYPE_EXPRS[st]()


def _gga() -> dict[str, pl.Expr]:
    q = _f(6).cast(pl.Int16, strict=False)
    alt = _num(9)
    fix = q.fill_null(0) > 0
    return dict(tod_us=_tod(1), lat=_ok(fix, _latlon(2, 3, "S")), lon=_ok(fix, _latlon(4, 5, "W")),
                alt=_ok(fix, alt), sep=_ok(fix, _num(11)), quality=q, nsat=_f(7).cast(pl.Int16, strict=False), hdop=_num(8),
                abs_mode=pl.when((q == 0) | ((q == 1) & (_f(7).cast(pl.Int16, strict=False) == 0))).then(1)
                .when(q.is_null()).then(None)
                .when(alt.is_not_null()).then(3).otherwise(2).cast(pl.Int8))


def _gns() -> dict[str, pl.Expr]:
    mode_s = _f(6)
    alt = _num(9)
    nofix = mode_s.str.replace_all("N", "", literal=True).str.len_bytes() == 0
    return dict(tod_us=_tod(1), lat=_ok(~nofix, _latlon(2, 3, "S")), lon=_ok(~nofix, _latlon(4, 5, "W")),
                alt=_ok(~nofix, alt), sep=_ok(~nofix, _num(10)), nsat=_f(7).cast(pl.Int16, strict=False), hdop=_num(8),
                pos_mode=_gns_mode(mode_s),
                abs_mode=pl.when(nofix).then(1).when(alt.is_not_null()).then(3).otherwise(2)
                .cast(pl.Int8))


POSITIONING_MODES = "ADFPR"
"""RMC/GNS mode indicators (NMEA 0183 v2.3+) of a position a power model may use: A autonomous,
D differential, F float RTK, P precise, R RTK. Not: E estimated (dead reckoning), M manual input,
S simulator, N no fix."""


def _gns_mode(mode_s: pl.Expr) -> pl.Expr:
    """One mode indicator for GNS's per-constellation string ("AN": GPS autonomous, GLONASS no fix):
    A when any constellation has a positioning mode, else the first character (E, M, S or N)."""
    any_fix = mode_s.str.contains(f"[{POSITIONING_MODES}]")
    first = mode_s.str.slice(0, 1)
    return pl.when(any_fix).then(pl.lit("A")).when(first.str.len_bytes() == 1).then(first)


def _rmc() -> dict[str, pl.Expr]:
    status = _f(2)
    fix = status == "A"
    mode = _f(12)  # NMEA 2.3+; in a 2.0 sentence field 12 is the checksum (two hex digits)
    return dict(tod_us=_tod(1), status=status, lat=_ok(fix, _latlon(3, 4, "S")),
                lon=_ok(fix, _latlon(5, 6, "W")), speed_kn=_ok(fix, _num(7)), course=_ok(fix, _num(8)),
                date=_date_ddmmyy(9),
                pos_mode=pl.when((mode.str.len_bytes() == 1) & mode.str.contains("^[ADEFMNPRS]$")).then(mode),
                abs_mode=pl.when(status == "V").then(1).cast(pl.Int8), a_flag=status == "A")


def _gll() -> dict[str, pl.Expr]:
    status = _f(6)
    fix = status == "A"
    return dict(tod_us=_tod(5), lat=_ok(fix, _latlon(1, 2, "S")), lon=_ok(fix, _latlon(3, 4, "W")),
                abs_mode=pl.when(status == "V").then(1).cast(pl.Int8), a_flag=status == "A")


def _vtg() -> dict[str, pl.Expr]:
    kn = _num(5)
    # a missing field 9 reads as "" (not null): both mean "not N" here
    fix = _f(9).fill_null("A") != "N"
    return dict(tod_us=pl.lit(None, dtype=pl.Int64), course=_ok(fix, _num(1)),
                speed_kn=_ok(fix, pl.when(kn.is_not_null()).then(kn).otherwise(_num(7) / 3.6 / KNOT_MPS)))


def _gsa() -> dict[str, pl.Expr]:
    m = _f(2).cast(pl.Int8, strict=False)
    return dict(tod_us=pl.lit(None, dtype=pl.Int64), pdop=_num(15), hdop=_num(16), vdop=_num(17),
                abs_mode=pl.when(m.is_between(1, 3)).then(m))


def _zda() -> dict[str, pl.Expr]:
    txt = pl.concat_str([_f(4), pl.lit("-"), _f(3), pl.lit("-"), _f(2)])
    return dict(tod_us=_tod(1), date=txt.str.to_date("%Y-%m-%d", strict=False))


_TYPE_EXPRS = {"GGA": _gga, "GNS": _gns, "RMC": _rmc, "GLL": _gll, "VTG": _vtg, "GSA": _gsa, "ZDA": _zda}


_CSV_OPTS = dict(has_header=False, separator=",", quote_char=None, truncate_ragged_lines=True,
                 empty_string_is_null=False, missing_columns="insert", extra_columns="ignore")


def fields_frame(arr: np.ndarray, gidx: np.ndarray, star: np.ndarray, ends: np.ndarray,
                  line_begin: np.ndarray, line_end: np.ndarray, cols: list[int]) -> pl.DataFrame:
    """Field columns ``c<i>`` (String, i in ``cols``) of the good lines ``gidx``, one row per line, by
    ``pl.read_csv`` on the chunk's bytes: each line's ``*`` and stripped trailing bytes become ``,``
    (so the checksum and CR are extra fields, never part of a field); lines not in ``gidx`` are cut
    out. A field missing at the end of a short sentence reads as "" (``split_exact`` gave null)."""
    b = arr.copy()
    gs = gidx[star[gidx] >= 0]
    b[star[gs]] = 44
    ge, gl = ends[gidx], line_end[gidx]
    for k in range(3):
        sel = ge + k < gl
        b[(ge + k)[sel]] = 44
    if len(gidx) != len(line_begin):
        # whole-line byte ranges of the runs of consecutive good lines
        brk = np.flatnonzero(np.diff(gidx) != 1)
        first = gidx[np.concatenate(([0], brk + 1))]
        last = gidx[np.concatenate((brk, [len(gidx) - 1]))]
        lo, hi = line_begin[first], np.minimum(line_end[last] + 1, len(b))
        if len(lo) < 20_000:
            mv = memoryview(b)
            data = b"".join(mv[s:e] for s, e in zip(lo.tolist(), hi.tolist()))
        else:
            d = np.zeros(len(b) + 1, np.int32)
            np.add.at(d, lo, 1)
            np.add.at(d, hi, -1)
            data = b[np.cumsum(d[:-1]).astype(bool)].tobytes()
    else:
        data = b.tobytes()
    if not data.endswith(b"\n"):
        data += b"\n"
    width = max(cols) + 1
    df = pl.read_csv(data, schema={f"c{i}": pl.String for i in range(width)}, columns=cols, **_CSV_OPTS)
    if df.height != len(gidx):   # pragma: no cover - every good line is one CSV row
        raise AssertionError(f"field split: {df.height} rows for {len(gidx)} sentences")
    return df


_POW10 = np.array([10 ** (6 - k) for k in range(7)] + [0], dtype=np.int64)


def tod_of(sub: pl.DataFrame, ap: np.ndarray, s0: np.ndarray, be: np.ndarray) -> pl.Series:
    """``_tod(1)`` of the rows of ``sub``: from the bytes where the field has the usual form, by the
    polars expression for the other rows."""
    fast, valid, us = _tod_fast(ap, s0, be)
    if not fast.all():
        slow = np.flatnonzero(~fast)
        t = sub.filter(pl.Series(~fast)).select(_tod(1)).to_series()
        us[slow] = t.fill_null(0).to_numpy()
        valid[slow] = t.is_not_null().to_numpy()
    s = pl.Series("tod_us", np.where(valid, us, 0), dtype=pl.Int64)
    return s if valid.all() else pl.select(pl.when(pl.Series(valid)).then(s)).to_series()


def _tod_fast(ap: np.ndarray, s0: np.ndarray, be: np.ndarray):
    """Time of day of field 1 (GGA, RMC, GNS, ZDA) read straight from the bytes (``ap``: the chunk with
    32 padding bytes; ``s0``: each line's ``$``; ``be``: its body end) when the field is ``hhmmss`` or
    ``hhmmss.f`` with 1-6 decimals - then the value is exactly that of ``_tod`` (decimal to integer
    microseconds; ``_tod`` rounds ``float(ss) * 1e6``, which for at most 6 decimals is the same
    integer). Returns (fast: the field has that form, valid: fast and a valid time, microseconds)."""
    p = s0 + 7                                    # '$' + 5-character address + ','
    m = ap[p[:, None] + np.arange(14)]            # the field's first 14 bytes, one row per line
    dig = m - np.uint8(48)                        # digits 0-9, anything else wraps to > 9
    isd = dig <= 9
    fast = isd[:, :6].all(axis=1)
    d = dig[:, :6].astype(np.int64)
    hh, mm, ss = d[:, 0] * 10 + d[:, 1], d[:, 2] * 10 + d[:, 3], d[:, 4] * 10 + d[:, 5]
    dot = m[:, 6] == 46
    run = np.logical_and.accumulate(isd[:, 7:14], axis=1) & dot[:, None]
    k = run.sum(axis=1)                           # decimals (7 = too many for the fast path)
    frac_us = (np.where(run[:, :6], dig[:, 7:13], 0).astype(np.int64) @ _POW10[:6] // 10
               if len(p) else np.zeros(0, np.int64))
    after = np.take_along_axis(m, np.where(dot, 7 + np.minimum(k, 6), 6)[:, None], axis=1)[:, 0]
    q = np.where(dot, p + 7 + k, p + 6)           # first byte after the field
    fast &= ((after == 44) | (q == be)) & (~dot | ((k >= 1) & (k <= 6)))
    us = hh * 3_600_000_000 + mm * 60_000_000 + ss * 1_000_000 + frac_us
    valid = fast & (hh < 24) & (mm < 60) & (ss < 61)
    return fast, valid, us
