"""Aligned 1 Hz frames (issue 5): GPS fixes and CAN signals on one UTC-second grid.

``build_frames`` turns the ``gps_fixes`` table (and optionally the CAN model inputs) of a mission
into the ``frames_1hz`` table (mobility.schemas.FRAMES_1HZ, plus extras). Decisions, in order:

1. **Receiver**: if several ``source_file`` values overlap in time, the file with the most valid
   epochs is kept, then (greedily, by valid epochs) every other file that overlaps no kept file
   (a receiver's log split in consecutive files stays whole). The others are listed in
   ``info["receivers_dropped"]`` (:class:`AlignedFrames`).
2. **Reduction to 1 Hz** (UTC second t): *mean over the centred second* — epochs in
   (t − 0.5, t + 0.5) weigh 1, epochs exactly on t ± 0.5 weigh ½ in each of the two seconds (so
   2, 5 and 10 Hz receivers with epochs on the tenths give a mean centred on t, and a 1 Hz receiver
   on whole seconds gives its own epoch). Seconds without an epoch stay gaps: a 0.5 Hz receiver
   gives every other second, nothing is interpolated. HDOP is the worst (max) of the second,
   satellites the fewest (min).
3. **Segments**: consecutive seconds with a fix more than ``cfg.gap_split_s`` apart start a new
   segment. Rows cover every second of each segment (gap seconds as null rows flagged
   ``no_epoch``/``no_fix``) plus seconds with no-fix epochs outside segments (segment null).
   No derivative, filter or shift crosses a segment boundary.
4. **Kinematics** (``kinematics = "thesis"``; the default ``"smoother"`` replaces speed,
   acceleration, dh/dt and grade by :mod:`mobility.kinematics` and adds their standard deviations,
   the quality flags below still judge the Eq. 11 accelerations of the raw speeds): UTM (zone
   of the centre of the fixes' bounding box, one pyproj Transformer per zone, cached). Distances are divided by the UTM point scale factor k = 0.9996·(1 + E²/2R²).
   Speed = receiver SOG (``speed_source`` "sog") or, where SOG is missing, the central
   difference of positions ("positions"). GPS lag L: speed_mps(t) = v_gps(t + L) (linear
   interpolation inside the segment, only on rows that have a fix), acceleration by Eq. 11
   (central difference, h = the spacing of the neighbouring seconds) of the shifted speed.
   dh/dt: height above the ellipsoid (MSL + geoid separation when HAE is missing, MSL when both
   are), running mean over ``cfg.elevation_filter_s`` seconds (window shrunk symmetrically at
   segment ends), then the central difference (thesis Sec. 4.3.10: 5 s, elevation offset 0 s).
   Grade = dh/dt / v with the unshifted GPS speed (same time base), where moving and v ≥ 0.5 m/s.
   Heading: receiver course (circular mean) or the geodesic bearing of the central displacement
   (``geodesic_bearing_deg``: right across the antimeridian and near the poles); null where not
   moving. The UTM zone of a track across the antimeridian is the one at 180° (``centre_lon_deg``). Turning radius: circle through three points
   spaced >= max(10 m, 2 s of travel) along the track (Haugen 2002 three-point method, thesis Sec. 4.2.4), only where
   moving. Moving: hysteresis on speed, on at >= 0.5 m/s, off below 0.2 m/s.
5. **Quality**: ``gps_flag`` lists the reasons (comma separated): ``no_epoch``, ``no_fix``,
   ``hdop>X``, ``sats<N``, ``|a|>A`` (A = vehicle.max_accel_mps2; thesis Sec. 4.4: three seconds
   with 7 and −8 m/s² removed), ``speed_spike`` (the second between a +A and a −A acceleration);
   ``gps_ok`` is true where there is no reason. Flagged seconds stay in the table.
6. **CAN**: logger time to UTC by the clock model of :mod:`mobility.clock`; each signal averaged
   over [t − 0.5 s, t + 0.5 s) of each UTC second (thesis Appendix B). Clutch engaged only if
   engaged for the whole second, brake on if on at any sample of the second (the seconds used for
   validation are then conservative). Gear: from the bus (median of the second) or inferred from
   engine rpm / wheel rpm against ratio × final drive (nearest within 10 %, wheel speed > 1 m/s).

In code, ``build_frames`` runs these steps, one function each: ``valid_epochs``,
``select_receivers``, ``heights_and_projection``, ``reduce_to_1hz``, ``second_grid`` (the 1 Hz
rows and segments), ``gps_speeds``, ``can_timing``, :func:`mobility.clock.align` (the CAN clock
and the GPS lag, an :class:`~mobility.clock.Alignment`), ``kinematics`` (speed, acceleration,
dh/dt: the step a smoother replaces), ``track`` (moving, grade, heading, turning radius),
``quality_flags``, ``can_to_1hz`` and ``assemble``; it returns :class:`AlignedFrames`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from datetime import datetime
from functools import lru_cache

import numpy as np
import polars as pl
from pyproj import Geod, Transformer

from mobility import fixes as _fixes
from mobility import grade as _grade
from mobility.clock import Alignment, CanTiming, GpsSpeeds, align, plain
from mobility.config import MissionConfig, max_grade
from mobility.errors import InputError
from mobility.schemas import FRAMES_1HZ, conform

REDUCTION = "mean over the centred second (epochs on t±0.5 s weigh 1/2)"
V_ON_MPS = 0.5  # moving hysteresis: on at >= 0.5 m/s
V_OFF_MPS = 0.2  # off below 0.2 m/s
TURN_SPACING_M = 10.0  # three-point method: points at least 10 m apart along the track
TURN_SPACING_S = 2.0  # ... and at least 2 s of travel apart
TURN_MAX_SPAN_S = 60  # ... and at most 60 s away
EARTH_R_M = 6371000.0
CAN_INPUTS = ("engine_speed_rpm", "engine_torque_nm", "wheel_speed_rpm", "wheel_speed_mps",
              "vehicle_speed_mps", "clutch_engaged", "brake_on", "gear", "drawbar_n")


# --------------------------------------------------------------------------- projection

def utm_epsg(lat_deg: float, lon_deg: float) -> int:
    """EPSG code of the WGS 84 / UTM zone containing (lat, lon) (326zz north, 327zz south)."""
    zone = int(math.floor((lon_deg + 180.0) / 6.0)) % 60 + 1
    return (32600 if lat_deg >= 0 else 32700) + zone


@lru_cache(maxsize=16)
def _transformer(epsg: int) -> Transformer:
    return Transformer.from_crs(4326, epsg, always_xy=True)


def project(lat_deg, lon_deg, epsg: int):
    """(lat, lon) degrees -> (x_m, y_m) in the given UTM zone (one cached Transformer per zone)."""
    return _transformer(epsg).transform(np.asarray(lon_deg, float), np.asarray(lat_deg, float))


def _utm_scale(x_m):
    """UTM point scale factor k ≈ 0.9996·(1 + E²/(2R²)), E = easting − 500 km (error < 1e-6)."""
    e = np.asarray(x_m, float) - 500000.0
    return 0.9996 * (1.0 + e * e / (2 * EARTH_R_M ** 2))


_GEOD = Geod(ellps="WGS84")


def geodesic_bearing_deg(lat1_deg, lon1_deg, lat2_deg, lon2_deg):
    """True bearing (deg from north, clockwise, in [0, 360)) of the WGS 84 geodesic from point 1 to
    point 2, at its middle: the circular mean of the forward azimuth at 1 and at 2 (pyproj
    ``Geod.inv``: az12, and az21 + 180°). Geodesic, so right across the antimeridian and near the
    poles, where a bearing in one UTM zone plus the meridian convergence is not (a zone far from
    the track, meridians converging within the central difference). NaN where the points coincide."""
    az12, az21, dist = _GEOD.inv(np.asarray(lon1_deg, float), np.asarray(lat1_deg, float),
                                 np.asarray(lon2_deg, float), np.asarray(lat2_deg, float))
    a1, a2 = np.radians(az12), np.radians(np.asarray(az21) + 180.0)
    mean = np.degrees(np.arctan2(np.sin(a1) + np.sin(a2), np.cos(a1) + np.cos(a2))) % 360.0
    return np.where(np.asarray(dist) > 0, mean, np.nan)


def centre_lon_deg(lon_deg) -> float:
    """Centre of the longitudes' bounding box, taken across the antimeridian when that is the
    shorter way round (179.99°E and 179.99°W centre on 180°, not on 0°)."""
    lon = np.asarray(lon_deg, float)
    lon = lon[np.isfinite(lon)]
    lo, hi = float(lon.min()), float(lon.max())
    if hi - lo <= 180.0:
        return 0.5 * (lo + hi)
    w = lon % 360.0  # [0, 360): a track across 180° is contiguous here
    c = 0.5 * (float(w.min()) + float(w.max()))
    return c - 360.0 if c >= 180.0 else c


# --------------------------------------------------------------------------- numeric helpers

def _neighbours(valid: np.ndarray, seg: np.ndarray):
    """Index of the previous/next valid row in the same segment (-1 where none)."""
    n = len(valid)
    idx = np.arange(n)
    prev = np.where(valid, idx, -1)
    prev = np.maximum.accumulate(np.concatenate([[-1], prev[:-1]]))
    nxt = np.where(valid, idx, n)
    nxt = np.minimum.accumulate(np.concatenate([nxt[1:], [n]])[::-1])[::-1]
    ok_p = (prev >= 0) & (seg[np.clip(prev, 0, n - 1)] == seg) & (seg >= 0)
    ok_n = (nxt < n) & (seg[np.clip(nxt, 0, n - 1)] == seg) & (seg >= 0)
    return np.where(ok_p, prev, -1), np.where(ok_n, nxt, -1)


def central_difference(t_s: np.ndarray, v: np.ndarray, seg: np.ndarray) -> np.ndarray:
    """Bozdech 2011 Eq. 11: a(t) = (v(t+h) − v(t−h)) / 2h, with the neighbouring valid seconds of the
    same segment (h = 1 s on a gap-free 1 Hz series; the neighbours' spacing otherwise). Units of
    v per second. NaN where v(t) or a neighbour is missing (segment ends)."""
    valid = np.isfinite(v)
    p, q = _neighbours(valid, seg)
    out = np.full(len(v), np.nan)
    ok = valid & (p >= 0) & (q >= 0)
    out[ok] = (v[q[ok]] - v[p[ok]]) / (t_s[q[ok]] - t_s[p[ok]])
    return out


def running_mean(t_s: np.ndarray, h: np.ndarray, seg: np.ndarray, window_s: float) -> np.ndarray:
    """Centred running mean over ``window_s`` seconds (thesis: 5 s) of a 1 Hz series on a full-second
    grid (rows consecutive seconds inside a segment). At segment ends the window shrinks
    symmetrically, so a linear h stays exact. NaN where h is missing."""
    n = len(h)
    half = int((round(window_s) - 1) // 2)
    out = np.full(n, np.nan)
    valid = np.isfinite(h)
    if half <= 0 or n == 0:
        out[valid] = h[valid]
        return out
    hv = np.where(valid, h, 0.0)
    cs = np.concatenate([[0.0], np.cumsum(hv)])
    cc = np.concatenate([[0], np.cumsum(valid)])
    for s in np.unique(seg[seg >= 0]):
        rows = np.flatnonzero((seg == s) & valid)
        if len(rows) == 0:
            continue
        lo, hi = rows[0], rows[-1]
        i = rows
        w = np.minimum(np.minimum(i - lo, hi - i), half)
        a, b = i - w, i + w + 1
        out[i] = (cs[b] - cs[a]) / (cc[b] - cc[a])
    return out


def turning_radius(x_m, y_m, seg, moving, spacing_m=TURN_SPACING_M, max_span=TURN_MAX_SPAN_S,
                   speed_mps=None, spacing_s=TURN_SPACING_S):
    """Three-point method (Haugen 2002; Bozdech 2011 Sec. 4.2.4): radius of the circle through
    P(a), P(t), P(c), where a and c are the nearest points at least D before and after t along the
    track, D = max(``spacing_m``, ``spacing_s``·speed) (not consecutive seconds: 1 Hz position noise
    at low speed fakes tight curves; the noise floor of R grows as D², so at speed the spacing grows
    too: with 5 cm jitter at 10 m/s a 10 m spacing gives straight-road minima near 250 m, 20 m
    spacing near 1 km). On a true circle R does not depend on D.
    R = |ab|·|bc|·|ca| / (4·area), m, corrected by the UTM scale factor. Inf for collinear points,
    NaN where not moving or no such points within ``max_span`` rows in the segment."""
    n = len(x_m)
    out = np.full(n, np.nan)
    valid = np.isfinite(x_m) & np.isfinite(y_m)
    k = _utm_scale(np.where(valid, x_m, 500000.0))
    for s in np.unique(seg[seg >= 0]):
        rows = np.flatnonzero((seg == s) & valid)
        if len(rows) < 3:
            continue
        x, y = x_m[rows], y_m[rows]
        d = np.hypot(np.diff(x), np.diff(y)) / k[rows[1:]]
        cum = np.concatenate([[0.0], np.cumsum(d)])
        D = np.full(len(rows), float(spacing_m))
        if speed_mps is not None:
            D = np.maximum(D, np.nan_to_num(spacing_s * speed_mps[rows], nan=0.0))
        ia = np.searchsorted(cum, cum - D, side="right") - 1
        ic = np.searchsorted(cum, cum + D, side="left")
        j = np.arange(len(rows))
        ok = (ia >= 0) & (ic < len(rows)) & moving[rows]
        ok &= (j - np.clip(ia, 0, None) <= max_span) & (np.clip(ic, None, len(rows) - 1) - j <= max_span)
        jj = j[ok]
        a, c = ia[ok], ic[ok]
        ax, ay, bx, by, cx, cy = x[a], y[a], x[jj], y[jj], x[c], y[c]
        ab = np.hypot(bx - ax, by - ay)
        bc = np.hypot(cx - bx, cy - by)
        ca = np.hypot(ax - cx, ay - cy)
        area2 = np.abs((bx - ax) * (cy - ay) - (by - ay) * (cx - ax))  # 2·area
        with np.errstate(divide="ignore", invalid="ignore"):
            r = np.where(area2 > 0, ab * bc * ca / (2.0 * area2), np.inf)
        out[rows[jj]] = r / k[rows[jj]]
    return out


def moving_hysteresis(speed_mps: np.ndarray, v_on=V_ON_MPS, v_off=V_OFF_MPS) -> np.ndarray:
    """Moving state from speed with hysteresis (on at >= v_on, off below v_off); the state is held
    through missing speeds, and reported null (NaN) there. Returns a float array 1/0/NaN."""
    out = np.full(len(speed_mps), np.nan)
    state = False
    for i, v in enumerate(speed_mps):
        if not np.isfinite(v):
            continue
        if state and v < v_off:
            state = False
        elif not state and v >= v_on:
            state = True
        out[i] = 1.0 if state else 0.0
    return out


def shift_series(t_s, v, seg, lag_s: float, rows_ok: np.ndarray) -> np.ndarray:
    """v_true(t) = v(t + lag) by linear interpolation within the segment, only on ``rows_ok``
    rows (rows with a GPS fix), NaN where t + lag is outside the segment's data."""
    out = np.full(len(v), np.nan)
    for s in np.unique(seg[seg >= 0]):
        rows = np.flatnonzero(seg == s)
        good = rows[np.isfinite(v[rows])]
        if len(good) == 0:
            continue
        tq = t_s[rows] + lag_s
        r = np.interp(tq, t_s[good], v[good], left=np.nan, right=np.nan)
        out[rows] = np.where(rows_ok[rows], r, np.nan)
    return out


# --------------------------------------------------------------------------- GPS

def select_receivers(fixes: pl.DataFrame) -> tuple[pl.DataFrame, list[str], list[str]]:
    """Keep the source file with most valid epochs and every other file that overlaps no kept one."""
    f = fixes.with_columns(pl.col("source_file").fill_null("<none>").alias("_src"))
    stats = (f.filter(pl.col("_valid")).group_by("_src")
             .agg(pl.len().alias("n"), pl.col("_t").min().alias("t0"), pl.col("_t").max().alias("t1"))
             .sort(["n", "_src"], descending=[True, False]))
    kept, dropped, spans = [], [], []
    for src, _n, t0, t1 in stats.iter_rows():
        if any(t0 <= b and a <= t1 for a, b in spans):
            dropped.append(src)
        else:
            kept.append(src)
            spans.append((t0, t1))
    f = f.filter(pl.col("_src").is_in(kept) | ~pl.col("_src").is_in(dropped))
    return f.drop("_src"), kept, dropped


def reduce_to_1hz(f: pl.DataFrame) -> pl.DataFrame:
    """Epochs -> UTC seconds (module docstring, step 2). ``f`` has _t (epoch s), _valid, x_m, y_m."""
    frac = pl.col("_t") - pl.col("_t").floor()
    edge = (frac - 0.5).abs() < 1e-3
    base = f.with_columns(
        pl.when(edge).then(pl.col("_t").floor()).otherwise((pl.col("_t") + 0.5).floor())
        .cast(pl.Int64).alias("sec"),
        pl.when(edge).then(0.5).otherwise(1.0).alias("w"),
        edge.alias("_edge"),
    )
    second = base.filter(pl.col("_edge")).with_columns((pl.col("sec") + 1).alias("sec"))
    e = pl.concat([base, second]).drop("_edge")
    ev = e.filter(pl.col("_valid"))
    rad = math.pi / 180

    def wmean(c):
        ok = pl.col(c).is_not_null() & pl.col(c).is_not_nan()
        return ((pl.when(ok).then(pl.col(c) * pl.col("w")).otherwise(0.0)).sum()
                / pl.when(ok).then(pl.col("w")).otherwise(0.0).sum()).alias(c)

    g = (ev.group_by("sec").agg(
        wmean("lat_deg"), wmean("lon_deg"), wmean("x_m"), wmean("y_m"), wmean("_h"),
        wmean("speed_mps"),
        (pl.col("course_deg") * rad).sin().mul(pl.col("w")).sum().alias("_cs"),
        (pl.col("course_deg") * rad).cos().mul(pl.col("w")).sum().alias("_cc"),
        pl.col("course_deg").is_not_null().any().alias("_has_course"),
        pl.col("hdop").max().alias("hdop"),
        pl.col("num_sats").min().alias("num_sats"),
        pl.len().alias("n_epochs"),
    ).with_columns(
        pl.when(pl.col("_has_course")).then((pl.arctan2(pl.col("_cs"), pl.col("_cc")) / rad) % 360)
        .otherwise(None).alias("course_deg"),
        pl.lit(True).alias("has_fix"),
    ).drop(["_cs", "_cc", "_has_course"]))
    # seconds with epochs but no valid fix; the kind of their epochs (simulator > manual > dead
    # reckoning > no fix: the most specific reason wins)
    rank = {"simulator": 0, "manual": 1, "dead_reckoning": 2, "no_fix": 3, "fix": 4}
    kinds = (e.select("sec", pl.col("_kind").replace_strict(rank, default=3, return_dtype=pl.Int8).alias("_r"))
             if "_kind" in e.columns else e.select("sec", pl.lit(3, pl.Int8).alias("_r")))
    allsec = e.group_by("sec").agg(pl.len().alias("n_all")).join(
        kinds.group_by("sec").agg(pl.col("_r").min()), on="sec", how="left").with_columns(
        pl.col("_r").replace_strict({v: k for k, v in rank.items()}, default="no_fix",
                                    return_dtype=pl.String).alias("epoch_kind")).drop("_r")
    out = allsec.join(g, on="sec", how="left").with_columns(pl.col("has_fix").fill_null(False))
    for c in ("speed_mps", "_h", "x_m", "y_m", "lat_deg", "lon_deg"):
        out = out.with_columns(pl.col(c).fill_nan(None))
    return out.sort("sec")


# --------------------------------------------------------------------------- CAN

def _can_speed_samples(can: pl.DataFrame, radius_m: float | None):
    """Per logger sample: wheel-based speed (m/s; wheels averaged), else vehicle speed."""
    ws = can.filter(pl.col("input") == "wheel_speed_mps")
    src = "wheel_speed_mps"
    if ws.height == 0 and radius_m:
        ws = can.filter(pl.col("input") == "wheel_speed_rpm").with_columns(
            pl.col("value") * (2 * math.pi * radius_m / 60.0))
        src = "wheel_speed_rpm"
    if ws.height == 0:
        ws = can.filter(pl.col("input") == "vehicle_speed_mps")
        src = "vehicle_speed_mps"
    if ws.height == 0:
        return None, None, None
    s = ws.group_by("t_log_s").agg(pl.col("value").mean()).sort("t_log_s")
    return s["t_log_s"].to_numpy(), s["value"].to_numpy(), src


POLLED_INPUTS = ("engine_speed_rpm", "engine_torque_nm", "engine_torque_pct", "vehicle_speed_mps")
"""Inputs an OBD-II logger polls (one PID after another, often seconds apart)."""
POLL_MIN_SPACING_S = 1.5  # an input sampled more sparsely than this is "polled"
POLL_MAX_GAP_S = 15.0  # ... and filled between two polls at most this far apart


def _fill_polled(c: pl.DataFrame) -> tuple[pl.DataFrame, dict[str, int]]:
    """Per-second means of polled inputs (median sample spacing > ``POLL_MIN_SPACING_S``) filled in
    the seconds between two polls by linear interpolation in UTC, where the two polls are at most
    min(2.5 × the median spacing, ``POLL_MAX_GAP_S``) apart: an OBD-II logger asking 28 PIDs in
    turn gives engine speed and torque 3 s apart every 7 s (CSS 7512BE4D), never in one second.
    Returns rows (sec, input, mean, filled=True) for the filled seconds, and the seconds filled per
    input."""
    rows, counts = [], {}
    for inp in POLLED_INPUTS:
        s = c.filter(pl.col("input") == inp).sort("_u")
        if s.height < 2:
            continue
        u, v = s["_u"].to_numpy(), s["value"].to_numpy()
        spacing = float(np.median(np.diff(u)))
        if not spacing > POLL_MIN_SPACING_S:
            continue
        max_gap = min(2.5 * spacing, POLL_MAX_GAP_S)
        secs = np.arange(np.ceil(u[0]), np.floor(u[-1]) + 1).astype(np.int64)
        have = set(s["sec"].unique().to_list())  # the seconds that have a sample of the input
        j = np.searchsorted(u, secs, side="right")
        ok = (j > 0) & (j < len(u))
        ok[ok] &= (u[j[ok]] - u[j[ok] - 1]) <= max_gap
        ok &= ~np.isin(secs, list(have))
        if not ok.any():
            continue
        rows.append(pl.DataFrame({"sec": secs[ok], "input": inp, "mean": np.interp(secs[ok], u, v)}))
        counts[inp] = int(ok.sum())
    if not rows:
        return pl.DataFrame(schema={"sec": pl.Int64, "input": pl.String, "mean": pl.Float64}), counts
    return pl.concat(rows), counts


def can_to_1hz(can: pl.DataFrame, offset_s: float, drift: float, vehicle, radius_m: float | None) -> pl.DataFrame:
    """Map logger time to UTC (``t_utc = offset_s + t_log / drift``, :mod:`mobility.clock`) and
    average each input over [t − 0.5 s, t + 0.5 s) (Appendix B). Polled inputs (OBD-II) are filled
    between polls (``_fill_polled``); ``can_filled`` names the inputs filled in a second."""
    c = can.with_columns(
        (pl.lit(offset_s) + pl.col("t_log_s") / drift + 0.5).floor().cast(pl.Int64).alias("sec"),
        (pl.lit(offset_s) + pl.col("t_log_s") / drift).alias("_u"))
    filled, _counts = _fill_polled(c)
    secs = pl.concat([c.select("sec"), filled.select("sec")]).unique().sort("sec")

    def col(inp, stat="mean"):
        # one input at a time, only the statistic it needs: the group-by's memory is one input's
        # samples, not every input's with four statistics (issue 15); the same rows, in the same
        # order, per (second, input) as one group-by over all inputs. Filled seconds of a polled
        # input (none of its samples) carry the interpolated value for every statistic.
        g = c.filter(pl.col("input") == inp).select("t_log_s", "sec", "value")
        if g.height > 1 and not g["t_log_s"].is_sorted():  # rows read back from the lake: any file order
            g = g.sort("t_log_s", maintain_order=True)
        out = (g.group_by("sec").agg(getattr(pl.col("value"), stat)().alias(inp)) if g.height
               else pl.DataFrame(schema={"sec": pl.Int64, inp: pl.Float64}))
        f = filled.filter(pl.col("input") == inp)
        if f.height:
            out = pl.concat([out, f.select("sec", pl.col("mean").alias(inp))], how="vertical_relaxed")
        return out

    out = secs
    for inp in ("engine_speed_rpm", "engine_torque_nm", "engine_torque_pct", "vehicle_speed_mps", "drawbar_n"):
        out = out.join(col(inp), on="sec", how="left")
    if filled.height:
        fl = (filled.group_by("sec")
              .agg(pl.col("input").cast(pl.String).sort().str.join(",").alias("can_filled")))
        out = out.join(fl, on="sec", how="left")
    else:
        out = out.with_columns(pl.lit(None, dtype=pl.String).alias("can_filled"))
    wm = col("wheel_speed_mps").rename({"wheel_speed_mps": "_wmps"})
    wr = col("wheel_speed_rpm").rename({"wheel_speed_rpm": "_wrpm"})
    out = out.join(wm, on="sec", how="left").join(wr, on="sec", how="left")
    k = 2 * math.pi * radius_m / 60.0 if radius_m else None
    wheel = pl.col("_wmps")
    if k is not None:
        wheel = pl.coalesce(pl.col("_wmps"), pl.col("_wrpm") * k)
    out = out.with_columns(wheel.alias("wheel_speed_mps"))
    out = out.join(col("clutch_engaged", "min"), on="sec", how="left")
    out = out.join(col("brake_on", "max"), on="sec", how="left")
    out = out.join(col("gear", "median"), on="sec", how="left")
    out = out.with_columns(
        (pl.col("clutch_engaged") >= 0.5).alias("clutch_engaged"),
        (pl.col("brake_on") >= 0.5).alias("brake_on"),
        pl.col("gear").round().cast(pl.Int16).alias("gear"),
    )
    # gear from engine-to-wheel speed ratio
    on_bus = pl.col("gear").is_not_null()
    if vehicle.gears and vehicle.final_drive and radius_m:
        n_eng = out["engine_speed_rpm"].to_numpy().astype(float)
        v_w = out["wheel_speed_mps"].to_numpy().astype(float)
        clutch = out["clutch_engaged"].to_numpy()
        overall = np.array([g.ratio * vehicle.final_drive for g in vehicle.gears])
        nums = np.array([g.gear for g in vehicle.gears])
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = n_eng / (v_w / (2 * math.pi * radius_m) * 60.0)
            err = np.abs(np.log(ratio[:, None] / overall[None, :]))
        j = np.nanargmin(np.where(np.isfinite(err), err, np.inf), axis=1)
        best = err[np.arange(len(j)), j]
        ok = (v_w > 1.0) & (best < math.log(1.10)) & np.isfinite(best)
        ok &= np.array([cl is None or bool(cl) for cl in clutch], dtype=bool)
        inferred = np.where(ok, nums[j], -1)
        inf_s = pl.Series("_ginf", inferred).cast(pl.Int16)
        out = out.with_columns(inf_s.replace(-1, None).alias("_ginf"))
        gear_src = (pl.when(on_bus).then(pl.lit("can"))
                    .when(pl.col("_ginf").is_not_null()).then(pl.lit("ratio")).otherwise(None))
        out = out.with_columns(gear_src.alias("gear_source"),
                               pl.coalesce(pl.col("gear"), pl.col("_ginf")).alias("gear")).drop("_ginf")
    else:
        out = out.with_columns(pl.when(on_bus).then(pl.lit("can")).otherwise(None).alias("gear_source"))
    return out.rename({"vehicle_speed_mps": "vehicle_speed_can_mps"}).drop(["_wmps", "_wrpm"])


def _epoch_s(t: datetime) -> float:
    """Epoch seconds of a datetime; naive datetimes are UTC (project convention)."""
    if t.tzinfo is None:
        return (t - datetime(1970, 1, 1)).total_seconds()
    return t.timestamp()


def _cfg_num(cfg: MissionConfig, key: str):
    v = (cfg.can or {}).get(key, "auto")
    if v == "auto" or v is None:
        return None
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise InputError("mission.toml", f"[can] '{key}' must be a number or \"auto\", got {v!r}")
    return float(v)


# --------------------------------------------------------------------------- the steps

def valid_epochs(fixes: pl.DataFrame) -> pl.DataFrame:
    """The ``gps_fixes`` rows with a UTC time, every optional column present, ``_t`` (epoch s) and
    ``_valid`` (a fix with a position); an error if there is no valid fix at all."""
    src_name = "gps_fixes"
    if fixes is None or fixes.height == 0:
        raise InputError(src_name, "no GPS epochs: the mission has no gps_fixes rows")
    need = ["utc", "lat_deg", "lon_deg", "fix_quality"]
    miss = [c for c in need if c not in fixes.columns]
    if miss:
        raise InputError(src_name, f"gps fixes lack columns {miss}")
    f = fixes
    for c, t in (("alt_msl_m", pl.Float64), ("geoid_sep_m", pl.Float64), ("alt_hae_m", pl.Float64),
                 ("speed_mps", pl.Float64), ("course_deg", pl.Float64), ("num_sats", pl.Int16),
                 ("hdop", pl.Float64), ("source_file", pl.String)):
        if c not in f.columns:
            f = f.with_columns(pl.lit(None, dtype=t).alias(c))
    f = f.with_columns(
        (pl.col("utc").cast(pl.Datetime("us")).dt.epoch("us") / 1e6).alias("_t"),
        _fixes.fix_kind_expr(f).alias("_kind"),
    ).with_columns(
        ((pl.col("_kind") == "fix") & pl.col("utc").is_not_null()).alias("_valid"),
    ).filter(pl.col("utc").is_not_null())
    if f.filter(pl.col("_valid")).height == 0:
        raise InputError(_fixes.fix_files(f) or src_name, _fixes.no_fix_sentence(fixes))
    return f


def heights_and_projection(f: pl.DataFrame) -> tuple[pl.DataFrame, int, bool]:
    """Height ``_h`` (HAE, else MSL + geoid separation, else MSL) and UTM ``x_m``/``y_m`` in the zone
    of the centre of the valid fixes' bounding box. Returns (epochs, EPSG code, any valid HAE)."""
    f = f.with_columns(pl.coalesce(pl.col("alt_hae_m"), pl.col("alt_msl_m") + pl.col("geoid_sep_m"),
                                   pl.col("alt_msl_m")).alias("_h"))
    has_hae = f.filter(pl.col("_valid") & pl.col("alt_hae_m").is_not_null()).height > 0
    fv = f.filter(pl.col("_valid"))
    epsg = utm_epsg(0.5 * (fv["lat_deg"].min() + fv["lat_deg"].max()), centre_lon_deg(fv["lon_deg"].to_numpy()))
    x, y = project(f["lat_deg"].fill_null(np.nan).to_numpy(), f["lon_deg"].fill_null(np.nan).to_numpy(), epsg)
    return f.with_columns(pl.Series("x_m", x), pl.Series("y_m", y)), epsg, has_hae


def receiver_rate_hz(f: pl.DataFrame) -> float:
    """Epoch rate of the kept receivers: 1 / median spacing of the valid epochs (NaN for one epoch)."""
    tt = np.unique(f.filter(pl.col("_valid"))["_t"].to_numpy())
    return float(1.0 / np.median(np.diff(tt))) if len(tt) > 1 else float("nan")


@dataclass(frozen=True)
class SecondGrid:
    """The 1 Hz rows of a mission (module docstring, step 3): every second of each segment plus
    seconds with no-fix epochs outside segments. ``table`` holds the 1 Hz reduction joined on
    ``sec``; ``t_s`` (float s), ``seg`` (-1 outside segments), ``has_fix``, ``has_epoch`` per row."""

    table: pl.DataFrame
    t_s: np.ndarray
    seg: np.ndarray
    has_fix: np.ndarray
    has_epoch: np.ndarray
    n_segments: int

    def arr(self, c: str) -> np.ndarray:
        """A column as a float array, null -> NaN."""
        return self.table[c].cast(pl.Float64).fill_null(np.nan).to_numpy()


def second_grid(r: pl.DataFrame, gap_split_s: float) -> SecondGrid:
    """Segments over the seconds with a fix (a gap > ``gap_split_s`` starts a new one) and the row
    grid, from the 1 Hz reduction ``r`` (:func:`reduce_to_1hz`)."""
    fx = r.filter(pl.col("has_fix")).select("sec")["sec"].to_numpy()
    brk = np.concatenate([[True], np.diff(fx) > gap_split_s])
    starts = fx[brk]
    ends = np.concatenate([fx[np.flatnonzero(brk)[1:] - 1], [fx[-1]]])
    grid = np.concatenate([np.arange(a, b + 1) for a, b in zip(starts, ends)])
    seg_grid = np.concatenate([np.full(b - a + 1, i) for i, (a, b) in enumerate(zip(starts, ends))])
    rows = pl.DataFrame({"sec": grid, "segment": seg_grid.astype(np.int32)})
    allsec = pl.DataFrame({"sec": r["sec"]})
    rows = rows.join(allsec, on="sec", how="full", coalesce=True).sort("sec")
    d = rows.join(r, on="sec", how="left")
    return SecondGrid(d, d["sec"].to_numpy().astype(float), d["segment"].fill_null(-1).to_numpy(),
                      d["has_fix"].fill_null(False).to_numpy(), d["n_all"].fill_null(0).to_numpy() > 0,
                      int(len(starts)))


def gps_speeds(g: SecondGrid) -> tuple[GpsSpeeds, np.ndarray]:
    """GPS speed per second before the lag: the receiver's SOG (``speed_source`` "sog") or, where
    SOG is missing, the central difference of positions ("positions"), distances divided by the UTM
    scale factor. Returns the speeds and the ``speed_source`` labels."""
    X, Y = g.arr("x_m"), g.arr("y_m")
    sog = g.arr("speed_mps")
    k = _utm_scale(np.where(np.isfinite(X), X, 500000.0))
    p, q = _neighbours(np.isfinite(X), g.seg)
    ok = np.isfinite(X) & (p >= 0) & (q >= 0)
    v_pos = np.full(len(X), np.nan)
    v_pos[ok] = (np.hypot(X[q[ok]] - X[p[ok]], Y[q[ok]] - Y[p[ok]]) / k[ok]
                 / (g.t_s[q[ok]] - g.t_s[p[ok]]))
    use_sog = np.isfinite(sog)
    v_raw = np.where(use_sog, sog, v_pos)
    source = np.where(use_sog, "sog", np.where(np.isfinite(v_pos), "positions", None))
    return GpsSpeeds(g.t_s, v_raw, sog, v_pos, g.has_fix), source


@dataclass(frozen=True)
class Kinematics:
    """Speed, acceleration and height rate per second (arrays on the 1 Hz grid; NaN where unknown)."""

    speed_mps: np.ndarray  # true speed v(t) = v_gps(t + lag)
    accel_mps2: np.ndarray  # Eq. 11 on speed_mps
    alt_filtered_m: np.ndarray  # running mean of the height
    dhdt_mps: np.ndarray  # Eq. 11 on alt_filtered_m (0 where a log without any height has a fix)


def kinematics(t_s: np.ndarray, x_m: np.ndarray, y_m: np.ndarray, alt_m: np.ndarray,
               speed_gps_mps: np.ndarray, seg: np.ndarray, has_fix: np.ndarray, *, lag_s: float,
               elevation_filter_s: float) -> Kinematics:
    """The finite-difference kinematics of the thesis (module docstring, step 4): speed_mps(t) =
    v_gps(t + lag_s) (linear interpolation inside the segment, rows with a fix only), acceleration by
    Eq. 11 of that speed, height running mean over ``elevation_filter_s`` then Eq. 11 for dh/dt; a
    log without any height gives dh/dt = 0 (flat ground) where there is a fix. Nothing crosses a
    segment (``seg``, -1 outside). ``x_m``/``y_m`` (UTM) are not used here; the signature is the one
    a smoother of positions and speeds plugs into."""
    speed = shift_series(t_s, speed_gps_mps, seg, float(lag_s), has_fix)
    accel = central_difference(t_s, speed, seg)
    h_f = running_mean(t_s, alt_m, seg, elevation_filter_s)
    dhdt = central_difference(t_s, h_f, seg)
    if not np.isfinite(alt_m).any():  # e.g. an RMC-only log: no height at all in the mission
        dhdt = np.where(has_fix, 0.0, np.nan)
    return Kinematics(speed, accel, h_f, dhdt)


@dataclass(frozen=True)
class Track:
    """Motion state and geometry per second."""

    moving: np.ndarray  # float 1/0/NaN (hysteresis on speed_mps)
    grade: np.ndarray
    heading_deg: np.ndarray
    turn_radius_m: np.ndarray


def track(g: SecondGrid, kin: Kinematics, speed_gps_mps: np.ndarray, epsg: int) -> Track:
    """Moving (hysteresis), grade = dh/dt / v with the unshifted GPS speed where moving and
    v ≥ V_ON_MPS, heading (receiver course, else the geodesic bearing of the central displacement;
    only where moving) and the three-point turning radius (module docstring, step 4)."""
    mov = moving_hysteresis(kin.speed_mps)
    moving = mov == 1.0
    with np.errstate(divide="ignore", invalid="ignore"):
        grade = np.where(moving & (speed_gps_mps >= V_ON_MPS), kin.dhdt_mps / speed_gps_mps, np.nan)
    X, Y = g.arr("x_m"), g.arr("y_m")
    course = g.arr("course_deg")
    p, q = _neighbours(np.isfinite(X), g.seg)
    ok = np.isfinite(X) & (p >= 0) & (q >= 0)
    hd_pos = np.full(len(X), np.nan)
    la, lo = g.arr("lat_deg"), g.arr("lon_deg")
    hd_pos[ok] = geodesic_bearing_deg(la[p[ok]], lo[p[ok]], la[q[ok]], lo[q[ok]])
    heading = np.where(np.isfinite(course), course, hd_pos)
    heading = np.where(moving, heading, np.nan)
    radius_m = turning_radius(X, Y, g.seg, moving, speed_mps=speed_gps_mps)
    return Track(mov, grade, heading, radius_m)


@dataclass(frozen=True)
class RoadGrade:
    """The grade step's result (:func:`road_grade`): grade (dh/dx), dh/dt used for P_grade, the
    height segment of each row, the seconds whose grade or dh/dt is implausible, and counts."""

    grade: np.ndarray
    dhdt_mps: np.ndarray
    height_segment: np.ndarray
    implausible: np.ndarray
    flag_label: str
    info: dict


def road_grade(g: SecondGrid, kin: Kinematics, trk: Track, speed_gps_mps: np.ndarray,
               cfg: MissionConfig, smooth=None) -> RoadGrade:
    """Grade and dh/dt of the road travelled (:mod:`mobility.grade`), after the kinematics whatever
    they are. ``grade_method = "motion"`` (default): dh/dt = V·grade while moving and 0 at rest
    (a vehicle at rest does no work), with the road grade of the kinematics: the smoother's θ
    (``smooth``, issue 16: a road-grade state per metre travelled, the height drift apart), else
    (``kinematics = "thesis"``) the least-squares dh/dx over ``grade_window_m`` of moving distance
    within height segments (``mobility.grade``); flagged where |grade| > ``max_grade``.
    ``"thesis"``: Eq. 9 as printed, dh/dt = Eq. 11 of the ``elevation_filter_s`` running mean of the
    height (within height segments), grade = dh/dt / V; flagged where |dh/dt| > max_grade·V +
    ``mobility.grade.DHDT_NOISE_MPS``. Height segments split at gaps, at the first fix after an
    epoch without a usable fix, at altitude steps and after long stops."""
    H = g.arr("_h")
    moving = trk.moving == 1.0
    known = np.isfinite(trk.moving)
    # the road's geometry is on the GPS time base: distance and moving from the unshifted speed
    mov_gps = moving_hysteresis(speed_gps_mps) == 1.0
    no_fix_epoch = g.has_epoch & ~g.has_fix
    hseg, why = _grade.height_segments(g.t_s, g.seg, g.has_fix, no_fix_epoch, H, mov_gps)
    n = len(g.t_s)
    v = kin.speed_mps
    info = {"height_segments": why, "grade_method": cfg.grade_method}
    if not np.isfinite(H).any():  # no altitude in the log: flat ground (kinematics says dh/dt = 0)
        grade = np.where(moving, 0.0, np.nan)
        return RoadGrade(grade, kin.dhdt_mps, hseg, np.zeros(n, bool), "", {**info, "grade_source": "none"})
    at_rest = g.has_fix & known & ~moving
    if cfg.grade_method == "thesis":
        h_f = running_mean(g.t_s, np.where(hseg >= 0, H, np.nan), hseg, cfg.elevation_filter_s)
        dhdt = central_difference(g.t_s, h_f, hseg)
        with np.errstate(divide="ignore", invalid="ignore"):
            grade = np.where(moving & (speed_gps_mps >= V_ON_MPS), dhdt / speed_gps_mps, np.nan)
        vv = np.nan_to_num(np.abs(v), nan=0.0)
        with np.errstate(invalid="ignore"):
            bad = np.abs(dhdt) > max_grade(cfg) * vv + _grade.DHDT_NOISE_MPS
        label, source = f"dhdt>{max_grade(cfg):g}V", "thesis-running-mean"
    elif smooth is not None:
        theta = np.asarray(smooth.grade, float)
        grade = np.where(moving, theta, np.nan)
        dhdt = np.where(moving, kin.dhdt_mps, np.where(at_rest, 0.0, np.nan))
        with np.errstate(invalid="ignore"):
            bad = np.abs(grade) > max_grade(cfg)
        label, source = f"grade>{max_grade(cfg):g}", "smoother"
    else:
        x = _grade.along_track_distance_m(g.t_s, speed_gps_mps, mov_gps, g.seg)
        use = mov_gps & np.isfinite(H)
        grade = _grade.grade_over_distance(x, H, hseg, use, cfg.grade_window_m)
        dhdt = np.where(moving, v * grade, np.where(at_rest, 0.0, np.nan))
        grade = np.where(moving | mov_gps, grade, np.nan)
        with np.errstate(invalid="ignore"):
            bad = np.abs(grade) > max_grade(cfg)
        label, source = f"grade>{max_grade(cfg):g}", "distance-fit"
    info.update({"grade_source": source, "n_grade_implausible": int(bad.sum()),
                 "n_moving_without_grade": int((moving & ~np.isfinite(grade)).sum())})
    return RoadGrade(grade, dhdt, hseg, bad, label, info)


def quality_flags(g: SecondGrid, accel_mps2: np.ndarray, cfg: MissionConfig,
                  extra: list[tuple[np.ndarray, str]] = ()) -> pl.Series:
    """``gps_flag`` per second (module docstring, step 5): the comma-separated reasons, null where
    none. Seconds whose epochs have no usable fix say why: ``no_fix``, ``dead_reckoning``,
    ``manual`` or ``simulator`` (:mod:`mobility.fixes`); ``extra``: further (mask, label) reasons."""
    n = len(g.t_s)
    amax = cfg.vehicle.max_accel_mps2
    big = np.abs(accel_mps2) > amax
    pp, qq = _neighbours(np.isfinite(accel_mps2), g.seg)
    spike = np.zeros(n, dtype=bool)
    okn = (pp >= 0) & (qq >= 0)
    spike[okn] = big[pp[okn]] & big[qq[okn]] & (accel_mps2[pp[okn]] * accel_mps2[qq[okn]] < 0)
    nofix = g.has_epoch & ~g.has_fix
    kind = (g.table["epoch_kind"].fill_null("no_fix").to_numpy() if "epoch_kind" in g.table.columns
            else np.full(n, "no_fix", dtype=object))
    reasons = [
        (~g.has_epoch, "no_epoch"),
        *((nofix & (kind == k), k) for k in ("no_fix", "dead_reckoning", "manual", "simulator")),
        (g.arr("hdop") > cfg.hdop_max, f"hdop>{cfg.hdop_max:g}"),
        (g.arr("num_sats") < cfg.min_sats, f"sats<{cfg.min_sats}"),
        (big, f"|a|>{amax:g}"),
        (spike, "speed_spike"),
        *extra,
    ]
    parts = [pl.when(pl.Series(m)).then(pl.lit(lbl)).otherwise(None) for m, lbl in reasons]
    fl = pl.DataFrame({"_": np.zeros(n)}).select(pl.concat_str(parts, separator=",", ignore_nulls=True)
                                                  .alias("gps_flag"))["gps_flag"]
    return fl.replace("", None)


def can_timing(can_inputs: pl.DataFrame | None, gnss_pairs: pl.DataFrame | None,
               can_start_utc: datetime | None, vehicle) -> tuple[pl.DataFrame | None, CanTiming | None, float | None]:
    """The CAN model inputs (t_log_s, input, value; nulls dropped) and what they offer for the clock
    (:class:`mobility.clock.CanTiming`), and the rolling radius used for wheel rpm; (None, None,
    None) for a mission without CAN inputs."""
    if can_inputs is None or can_inputs.height == 0:
        return None, None, None
    missc = [c for c in ("t_log_s", "input", "value") if c not in can_inputs.columns]
    if missc:
        raise InputError("can inputs", f"missing columns {missc}")
    can = can_inputs.select(pl.col("t_log_s").cast(pl.Float64), pl.col("input").cast(pl.Categorical),
                            pl.col("value").cast(pl.Float64)).drop_nulls()
    radius = vehicle.rolling_radius_m
    note = None
    if radius is None:
        driven = [a for a in vehicle.axles if a.driven] or list(vehicle.axles)
        radius = driven[0].tire.diameter_m / 2 if driven else None
        note = "vehicle has no rolling_radius_m: tire diameter/2 used"
    can_t, can_v, can_src = _can_speed_samples(can, radius)
    pairs = gnss_pairs is not None and gnss_pairs.height > 0
    timing = CanTiming(
        can_t, can_v, can_src,
        median_t_log_s=float(np.median(can["t_log_s"].to_numpy())) if can.height else None,
        gnss_t_log_s=gnss_pairs["t_log_s"].to_numpy() if pairs else None,
        gnss_utc_s=gnss_pairs["gnss_utc_s"].to_numpy() if pairs else None,
        start_utc_s=None if can_start_utc is None else _epoch_s(can_start_utc),
        rolling_radius_note=note,
    )
    return can, timing, radius


CAN_COLUMNS = {"engine_speed_rpm": pl.Float64, "engine_torque_nm": pl.Float64, "engine_torque_pct": pl.Float64,
               "can_filled": pl.String,
               "wheel_speed_mps": pl.Float64, "gear": pl.Int16, "clutch_engaged": pl.Boolean,
               "brake_on": pl.Boolean, "vehicle_speed_can_mps": pl.Float64, "gear_source": pl.String}


def assemble(g: SecondGrid, epsg: int, speeds: GpsSpeeds, speed_source: np.ndarray, kin: Kinematics,
             trk: Track, gps_flag: pl.Series, can1: pl.DataFrame | None) -> pl.DataFrame:
    """The ``frames_1hz`` table (conformed to FRAMES_1HZ) from the steps' arrays and the CAN seconds."""
    d = g.table
    n = d.height

    def nan_to_null(a, name):
        return pl.Series(name, a, dtype=pl.Float64).fill_nan(None)

    frames = pl.DataFrame([
        pl.Series("sec", d["sec"].to_numpy()),
        pl.Series("segment", np.where(g.seg >= 0, g.seg, -1)).cast(pl.Int32).replace(-1, None),
        nan_to_null(g.arr("x_m"), "x_m"), nan_to_null(g.arr("y_m"), "y_m"),
        pl.Series("utm_epsg", np.full(n, epsg)).cast(pl.Int32),
        nan_to_null(g.arr("lat_deg"), "lat_deg"), nan_to_null(g.arr("lon_deg"), "lon_deg"),
        nan_to_null(g.arr("_h"), "alt_hae_m"), nan_to_null(kin.speed_mps, "speed_mps"),
        nan_to_null(kin.accel_mps2, "accel_mps2"),
        nan_to_null(kin.dhdt_mps, "dhdt_mps"), nan_to_null(trk.grade, "grade"),
        nan_to_null(trk.heading_deg, "heading_deg"),
        nan_to_null(trk.turn_radius_m, "turn_radius_m"), nan_to_null(g.arr("hdop"), "hdop"),
        pl.Series("num_sats", d["num_sats"]).cast(pl.Int16),
        pl.Series("moving", [None if not np.isfinite(m) else bool(m) for m in trk.moving], dtype=pl.Boolean),
        gps_flag.is_null().alias("gps_ok"),
        gps_flag,
        pl.Series("speed_source", speed_source.tolist(), dtype=pl.String),
        nan_to_null(speeds.speed_mps, "speed_gps_mps"),
        nan_to_null(kin.alt_filtered_m, "alt_filtered_m"),
        pl.Series("n_epochs", d["n_epochs"].fill_null(0)).cast(pl.Int32),
    ])
    if can1 is not None:
        keep = ["sec"] + [c for c in list(CAN_COLUMNS) + ["drawbar_n"] if c in can1.columns]
        frames = frames.join(can1.select(keep), on="sec", how="left")
    for c, t in CAN_COLUMNS.items():
        if c not in frames.columns:
            frames = frames.with_columns(pl.lit(None, dtype=t).alias(c))
    frames = frames.with_columns(pl.from_epoch("sec", time_unit="s").cast(pl.Datetime("us")).alias("utc"))
    return conform(frames.drop("sec"), FRAMES_1HZ, "frames_1hz")


# --------------------------------------------------------------------------- smoother (issue 16)

KIN_COLUMNS = ("speed_sd_mps", "accel_sd_mps2", "speed_accel_corr", "dhdt_sd_mps", "grade_sd")


def speed_spikes(accel: np.ndarray, seg: np.ndarray, amax: float) -> np.ndarray:
    """Seconds between a +A and a −A acceleration (the ``speed_spike`` flag of step 5)."""
    big = np.abs(accel) > amax
    pp, qq = _neighbours(np.isfinite(accel), seg)
    spike = np.zeros(len(accel), dtype=bool)
    okn = (pp >= 0) & (qq >= 0)
    spike[okn] = big[pp[okn]] & big[qq[okn]] & (accel[pp[okn]] * accel[qq[okn]] < 0)
    return spike


def smoothed_kinematics(g: SecondGrid, speeds: GpsSpeeds, speed_source: np.ndarray, alt_m: np.ndarray,
                        alignment: Alignment, spikes: np.ndarray, epochs: pl.DataFrame, cfg: MissionConfig):
    """Speed, acceleration, dh/dt, grade and their variances from :mod:`mobility.kinematics` (the
    mission.toml ``kinematics = "smoother"`` default): SOG (lag-corrected inside the smoother),
    the speed from positions where SOG is missing, the height; the speed spikes' SOG is left out.
    The receiver's noise prior is ``cfg.receiver`` or the epochs' most common GGA fix quality; its
    velocity filter ``cfg.speed_window_s`` (SOG as the mean over that window, 0 = instantaneous)."""
    from mobility import kinematics as K

    src = np.asarray(speed_source, dtype=object)
    inp = K.make_inputs(g.t_s, g.seg, g.has_fix, np.where(src == "sog", speeds.speed_mps, np.nan),
                        np.where(src == "positions", speeds.speed_mps, np.nan), alt_m, g.arr("hdop"),
                        alignment.gps_lag_s, exclude=spikes)
    fq = epochs["fix_quality"].cast(pl.Float64).fill_null(np.nan).to_numpy() if "fix_quality" in epochs.columns else None
    lag_sd = max(K.LAG_SD_FLOOR_S, float(alignment.gps_lag_stderr_s or 0.0))
    return K.smooth_kinematics(inp, K.profile_for(fq, cfg.receiver), lag_sd_s=lag_sd,
                               speed_window_s=cfg.speed_window_s)


def kin_info(kin) -> dict:
    """The smoother's fitted hyper-parameters as ``kin_*`` facts (the alignment table), from which later
    stages regenerate its posterior (mobility.uncertainty)."""
    from mobility.kinematics import params_to_info

    return params_to_info(kin.params)


def kin_columns(kin, n: int) -> list[pl.Series]:
    """The smoother's standard deviations as frames columns (null under ``kinematics = "thesis"``)."""
    if kin is None:
        return [pl.Series(c, [None] * n, dtype=pl.Float64) for c in KIN_COLUMNS]

    def s(name, a):
        return pl.Series(name, a, dtype=pl.Float64).fill_nan(None)

    return [s("speed_sd_mps", kin.speed_sd_mps), s("accel_sd_mps2", kin.accel_sd_mps2),
            s("speed_accel_corr", kin.speed_accel_corr), s("dhdt_sd_mps", kin.dhdt_sd_mps),
            s("grade_sd", kin.grade_sd)]


# --------------------------------------------------------------------------- main

CAN_GNSS_DEFAULT_LAG_S = 0.0
"""GPS lag of a receiver whose solution comes over CAN when it cannot be estimated: its epochs carry
their own GNSS time (not the arrival time of an NMEA sentence, the thesis' 2 s)."""


def is_can_gnss(fixes: pl.DataFrame) -> bool:
    """True for ``gps_fixes`` built from GNSS on the CAN bus (``mobility.can.gnss``): they carry the
    logger time of each epoch (``t_log_s``) and the receiver's id."""
    return (fixes is not None and {"t_log_s", "receiver"} <= set(fixes.columns)
            and fixes.height > 0 and fixes["receiver"].null_count() < fixes.height)


def frames_warnings(info: dict, alignment: Alignment, cfg: MissionConfig) -> list[str]:
    """The frames stage's warnings, one sentence each: receivers dropped, CAN not aligned, a logger
    clock hours off, a GPS lag that fell back to its default, implausible grades."""
    w = []
    if info.get("receivers_dropped"):
        w.append(f"GPS log(s) {info['receivers_dropped']} overlap {info['receiver_source_files']} in time "
                 "and were not used (one receiver per second)")
    if alignment.can_note:
        w.append(alignment.can_note + "; the CAN data are not used (no measured power)")
    off_h = (alignment.clock_details or {}).get("clock_off_prior_h")
    if off_h is not None and alignment.can_aligned:
        w.append(f"the CAN logger's clock is {off_h:+.2f} h off its own start time / stamps (a logger set to "
                 f"local time, or never set): aligned by speed correlation, offset "
                 f"{alignment.can_clock_offset_s:.2f} s")
    if alignment.gps_lag_method in ("default", "default-can-gnss") and cfg.gps_lag_source == "auto" \
            or alignment.gps_lag_method == "default-can-gnss":
        w.append(f"GPS lag {alignment.gps_lag_s:g} s by default: {alignment.gps_lag_note}")
    n = info.get("n_grade_implausible") or 0
    if n:
        w.append(f"{n} seconds with a grade steeper than max_grade = {max_grade(cfg):g} (or dh/dt beyond it) "
                 "are flagged and not counted")
    return w

@dataclass(frozen=True)
class AlignedFrames:
    """What :func:`build_frames` returns. ``frames``: the ``frames_1hz`` table; ``alignment``: the
    clock and lag decision (:class:`mobility.clock.Alignment`), what the later stages use; ``info``:
    every fact of the stage as a plain dict (receivers, grid, height, ``alignment.as_dict()``,
    counts) for metadata and the ``alignment`` table (``mobility.pipeline.alignment_table``)."""

    frames: pl.DataFrame
    alignment: Alignment
    info: dict = field(default_factory=dict)


def build_frames(fixes: pl.DataFrame, cfg: MissionConfig, can_inputs: pl.DataFrame | None = None,
                 gnss_pairs: pl.DataFrame | None = None,
                 can_start_utc: datetime | None = None) -> AlignedFrames:
    """The ``frames_1hz`` table of a mission (see the module docstring for every decision)."""
    f, kept, dropped = select_receivers(valid_epochs(fixes))
    f, epsg, has_hae = heights_and_projection(f)
    g = second_grid(reduce_to_1hz(f), cfg.gap_split_s)
    speeds, speed_source = gps_speeds(g)
    can, timing, radius = can_timing(can_inputs, gnss_pairs, can_start_utc, cfg.vehicle)
    from_can = is_can_gnss(fixes)
    lag_s, lag_source = cfg.gps_lag_s, cfg.gps_lag_source
    if from_can and lag_source == "default":  # not the thesis' 2 s: estimate it, else 0
        lag_s, lag_source = CAN_GNSS_DEFAULT_LAG_S, "auto"
    alignment = align(speeds, timing, gps_lag_s=lag_s, gps_lag_source=lag_source,
                      clock_offset_s=_cfg_num(cfg, "clock_offset_s") if timing else None,
                      clock_drift=_cfg_num(cfg, "clock_drift") if timing else None)
    if from_can and cfg.gps_lag_source == "default" and alignment.gps_lag_method == "default":
        alignment = replace(alignment, gps_lag_method="default-can-gnss", gps_lag_note=(
            "GNSS from the CAN bus: its lag could not be estimated (" + str(alignment.gps_lag_note or "")
            + "); 0 s used, not the thesis' 2 s of an NMEA receiver"))
    H = g.arr("_h")
    kin = thesis = kinematics(g.t_s, g.arr("x_m"), g.arr("y_m"), H, speeds.speed_mps, g.seg, g.has_fix,
                              lag_s=alignment.gps_lag_s, elevation_filter_s=cfg.elevation_filter_s)
    smooth = None
    kin_note = None
    if cfg.kinematics == "smoother":  # issue 16: speed, acceleration, dh/dt and grade from the smoother
        try:
            smooth = smoothed_kinematics(g, speeds, speed_source, H, alignment,
                                         speed_spikes(thesis.accel_mps2, g.seg, cfg.vehicle.max_accel_mps2), f, cfg)
            kin = Kinematics(smooth.speed_mps, smooth.accel_mps2, thesis.alt_filtered_m, smooth.dhdt_mps)
        except (np.linalg.LinAlgError, ValueError, FloatingPointError) as e:  # never lose the mission
            kin_note = f"the smoother failed ({type(e).__name__}: {e}); the thesis' filters were used"
    trk = track(g, kin, speeds.speed_mps, epsg)
    if smooth is not None:  # the road grade θ itself, on the same seconds as the thesis' dh/dt / v
        trk = replace(trk, grade=np.where(np.isfinite(trk.grade), smooth.grade, np.nan))
    # the road's grade and the dh/dt of P_grade (mobility.grade), after the kinematics whatever they are
    rg = road_grade(g, kin, trk, speeds.speed_mps, cfg, smooth=smooth)
    kin = Kinematics(kin.speed_mps, kin.accel_mps2, kin.alt_filtered_m, rg.dhdt_mps)
    trk = Track(trk.moving, rg.grade, trk.heading_deg, trk.turn_radius_m)
    # flags judge the raw data: Eq. 11 accelerations
    gps_flag = quality_flags(g, thesis.accel_mps2, cfg, [(rg.implausible, rg.flag_label)] if rg.flag_label else [])
    can1 = None
    if can is not None and alignment.can_aligned:
        can1 = can_to_1hz(can, alignment.can_clock_offset_s, alignment.can_clock_drift, cfg.vehicle, radius)
    frames = assemble(g, epsg, speeds, speed_source, kin, trk, gps_flag, can1)
    frames = frames.with_columns(kin_columns(smooth, frames.height))
    if smooth is not None and cfg.grade_method == "motion":  # a vehicle at rest: dh/dt exactly 0
        at_rest = (frames["moving"] == False).fill_null(False)  # noqa: E712
        frames = frames.with_columns(pl.when(at_rest).then(0.0).otherwise(pl.col("dhdt_sd_mps"))
                                     .alias("dhdt_sd_mps"))
    if not np.isfinite(H).any():
        height = "none: the log has no altitude; dh/dt and grade taken as 0 (flat ground)"
    else:
        height = "hae" if has_hae else "msl (no HAE or geoid separation)"
    info = {
        "reduction": REDUCTION, "receiver_rate_hz": receiver_rate_hz(f), "receiver_source_files": kept,
        "receivers_dropped": dropped, "utm_epsg": epsg, "gap_split_s": cfg.gap_split_s,
        "height": height, "moving_thresholds_mps": (V_ON_MPS, V_OFF_MPS),
        **alignment.as_dict(),
        "kinematics": cfg.kinematics if kin_note is None else "thesis", "kinematics_note": kin_note,
        **({} if smooth is None else kin_info(smooth)),
        "n_segments": g.n_segments, "n_seconds": int(frames.height),
        "n_seconds_with_fix": int(g.has_fix.sum()),
        "n_gps_flagged": int(frames["gps_ok"].not_().sum()),
        "n_speed_from_positions": int((speed_source == "positions").sum()),
        "n_can_seconds": 0 if can1 is None else int(frames["wheel_speed_mps"].is_not_null().sum()),
        "fix_kinds": _fixes.fix_kinds(fixes),
        "gps_source": "can" if from_can else "nmea",
        **rg.info,
    }
    info["warnings"] = frames_warnings(info, alignment, cfg)
    return AlignedFrames(frames, alignment, plain(info))
