"""Fleet database benchmark: N missions × 1 day at 1 Hz written through mobility.lake, the catalog
rebuilt with mobility.catalog, and three typical queries in DuckDB (peer: polars lazy scans of
the same Parquet files, in the same process).

    python benchmarks/bench_fleet.py                   # 200 missions (17.3 M rows per 1 Hz table)
    python benchmarks/bench_fleet.py --missions 20 --lake /tmp/fleet-bench-small

Prints: the cost of adding one mission (all its tables) at fleet sizes 20, 50, 100, 200 (it must
not grow), the catalog rebuild time at each size, query times (best of 3) and peak RSS.
"""
from __future__ import annotations

import argparse
import datetime as dt
import resource
import shutil
import sys
import time
from pathlib import Path

import numpy as np
import polars as pl

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from timing import best_of  # noqa: E402

from mobility.catalog import connect, rebuild_catalog  # noqa: E402
from mobility.config import parse_mission  # noqa: E402
from mobility.duty import duty_cycle, exceedance, mission_summary  # noqa: E402
from mobility.lake import Lake  # noqa: E402
from mobility.schemas import FRAMES_1HZ, POWER_1HZ, conform  # noqa: E402
from mobility.vehicles import THESIS_BINS_KW  # noqa: E402

N_DAY = 86_400
TYPES = ["suv", "stryker", "truck", "hmmwv"]
SITES = ["fort-lewis", "pta", "yakima", "fort-bragg", "ntc"]
CFG = parse_mission({"vehicle": "equinox-2005"})


def synth_mission(k: int) -> tuple[pl.DataFrame, pl.DataFrame]:
    """One day of plausible 1 Hz frames + power (moving ~20 % of the day, in bouts)."""
    rng = np.random.default_rng(k)
    t0 = dt.datetime(2011, 1, 1) + dt.timedelta(days=k)
    utc = pl.datetime_range(t0, t0 + dt.timedelta(seconds=N_DAY - 1), "1s", eager=True, time_unit="us")
    moving = (np.convolve(rng.random(N_DAY) < 0.002, np.ones(100), "same") > 0)
    tt = np.arange(N_DAY)
    v = np.where(moving, 7 + 4 * np.sin(2 * np.pi * tt / 300 + k) + rng.normal(0, 0.1, N_DAY), 0.0)
    a = np.gradient(v)
    dhdt = np.where(moving, rng.normal(0, 0.15, N_DAY), 0.0)
    scale = 1.0 + (k % len(TYPES))
    p_mr = 0.15 * v * scale
    p_grade = 20.9 * dhdt * scale
    p_in = 2.7 * a * v * scale
    p_drag = 0.0007 * v**3
    p_mob = p_mr + p_grade + p_in + p_drag
    frames = pl.DataFrame({
        "utc": utc, "x_m": np.cumsum(v), "y_m": np.zeros(N_DAY), "utm_epsg": np.full(N_DAY, 32610, np.int32),
        "lat_deg": np.full(N_DAY, 47.1), "lon_deg": np.full(N_DAY, -122.5), "alt_hae_m": 100 + np.cumsum(dhdt),
        "speed_mps": v, "accel_mps2": a, "dhdt_mps": dhdt, "grade": np.zeros(N_DAY),
        "heading_deg": np.zeros(N_DAY), "turn_radius_m": np.full(N_DAY, 1e4), "hdop": rng.uniform(0.7, 3, N_DAY),
        "num_sats": np.full(N_DAY, 9, np.int16), "moving": moving, "gps_ok": np.ones(N_DAY, bool),
        "engine_speed_rpm": None, "engine_torque_nm": None, "wheel_speed_mps": None, "gear": None,
        "clutch_engaged": None, "brake_on": None,
    })
    power = pl.DataFrame({
        "utc": utc, "p_mr_kw": p_mr, "p_grade_kw": p_grade, "p_inertia_kw": p_in, "p_drag_kw": p_drag,
        "p_drawbar_kw": np.zeros(N_DAY), "p_mobility_kw": p_mob, "p_engine_kw": None,
        "p_drivewheel_kw": None, "ci_kpa": np.full(N_DAY, 4137.0), "valid": np.ones(N_DAY, bool),
    })
    return conform(frames, FRAMES_1HZ), conform(power, POWER_1HZ)


def add_mission(lake: Lake, k: int, data) -> dict[str, float]:
    """Everything one mission adds to the lake; returns seconds for derive and write."""
    frames, power = data
    vid, mid = f"veh-{k % 50:03d}", f"m{k:04d}"
    t0 = time.perf_counter()
    duty = duty_cycle(power, frames, THESIS_BINS_KW)
    exc = exceedance(power, frames)
    summ = mission_summary(frames, power, CFG)
    mis = pl.DataFrame({"vehicle_type": [TYPES[k % len(TYPES)]], "site": [SITES[k % len(SITES)]],
                        "start_utc": [frames["utc"][0]], "end_utc": [frames["utc"][-1]], "status": ["ok"]})
    t1 = time.perf_counter()
    for table, df in (("frames_1hz", frames), ("power_1hz", power), ("duty_cycle", duty),
                      ("exceedance", exc), ("mission_summary", summ), ("missions", mis)):
        lake.write(table, vid, mid, df)
    t2 = time.perf_counter()
    return {"derive_s": t1 - t0, "write_s": t2 - t1}


QUERIES = {
    "fleet duty cycle by vehicle type": "SELECT * FROM fleet_duty_cycle_by_vehicle_type ORDER BY vehicle_type, bin_lo_kw",
    "top 10 missions by peak-20% power": (
        "SELECT vehicle_id, mission_id, vehicle_type, site, peak20_avg_positive_kw FROM fleet_mission_summary "
        "ORDER BY peak20_avg_positive_kw DESC LIMIT 10"),
    "one mission's exceedance curve": (
        "SELECT p_kw, share_greater FROM exceedance WHERE vehicle_id = 'veh-007' AND mission_id = 'm0007' ORDER BY p_kw"),
    "top 10 missions by max 1 Hz power (17 M-row scan)": (
        "SELECT vehicle_id, mission_id, max(p_mobility_kw) AS p FROM power_1hz GROUP BY ALL ORDER BY p DESC LIMIT 10"),
    "energy per km by site": (
        "SELECT site, sum(positive_energy_kwh) / sum(distance_km) AS kwh_per_km FROM fleet_mission_summary GROUP BY site"),
}


def peer_polars(root: str, name: str) -> pl.DataFrame:
    """The same query with polars lazy scans over the same files (the peer)."""
    g = f"{root}/{{}}/*/*/data.parquet"
    if name.startswith("fleet duty"):
        d = pl.scan_parquet(g.format("duty_cycle"))
        m = pl.scan_parquet(g.format("missions")).select("vehicle_id", "mission_id", "vehicle_type")
        j = d.join(m, on=["vehicle_id", "mission_id"], how="left").group_by(
            "vehicle_type", "bin_lo_kw", "bin_hi_kw").agg(pl.col("seconds").sum())
        return j.with_columns(share=pl.col("seconds") / pl.col("seconds").sum().over("vehicle_type")).collect()
    if name.startswith("top 10 missions by peak"):
        return pl.scan_parquet(g.format("mission_summary")).sort("peak20_avg_positive_kw", descending=True).head(10).collect()
    if name.startswith("one mission"):
        return pl.scan_parquet(g.format("exceedance")).filter(
            (pl.col("vehicle_id") == "veh-007") & (pl.col("mission_id") == "m0007")).sort("p_kw").collect()
    if name.startswith("top 10 missions by max"):
        return (pl.scan_parquet(g.format("power_1hz")).group_by("vehicle_id", "mission_id")
                .agg(p=pl.col("p_mobility_kw").max()).sort("p", descending=True).head(10).collect())
    s = pl.scan_parquet(g.format("mission_summary"))
    m = pl.scan_parquet(g.format("missions")).select("vehicle_id", "mission_id", "site")
    return (s.join(m, on=["vehicle_id", "mission_id"]).group_by("site")
            .agg(kwh_per_km=pl.col("positive_energy_kwh").sum() / pl.col("distance_km").sum()).collect())




def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--missions", type=int, default=200)
    ap.add_argument("--lake", default="/tmp/fleet-bench")
    ap.add_argument("--keep", action="store_true", help="reuse an existing lake of the right size")
    args = ap.parse_args()
    root = args.lake
    if not args.keep:
        shutil.rmtree(root, ignore_errors=True)
    lake = Lake(root)
    checkpoints = [c for c in (20, 50, 100, 200) if c <= args.missions] or [args.missions]
    print(f"fleet benchmark: {args.missions} missions × {N_DAY} s at 1 Hz -> {root}")
    print(f"{'fleet size':>10} {'gen s':>7} {'derive s':>9} {'write s':>8} {'add total s':>11} {'rebuild s':>10}")
    t_all = time.perf_counter()
    gen_total = write_total = 0.0
    start = len(lake.missions("missions")) if args.keep else 0
    for k in range(start, args.missions):
        tg = time.perf_counter()
        data = synth_mission(k)
        gen = time.perf_counter() - tg
        r = add_mission(lake, k, data)
        gen_total += gen
        write_total += r["write_s"]
        if k + 1 in checkpoints:
            # re-add the same mission (re-materialisation: replaces, never duplicates) and rebuild
            r2 = add_mission(lake, k, data)
            st = rebuild_catalog(root)
            print(f"{k + 1:>10} {gen:>7.2f} {r2['derive_s']:>9.3f} {r2['write_s']:>8.3f} "
                  f"{r2['derive_s'] + r2['write_s']:>11.3f} {st['seconds']:>10.3f}")
    print(f"built in {time.perf_counter() - t_all:.1f} s (synthesis {gen_total:.1f} s, lake writes {write_total:.1f} s)")
    st = rebuild_catalog(root)
    con = connect(root)
    n_rows = con.execute("SELECT count(*) FROM power_1hz").fetchone()[0]
    dup = con.execute("SELECT count(*) FROM (SELECT vehicle_id, mission_id, utc FROM power_1hz "
                      "GROUP BY ALL HAVING count(*) > 1)").fetchone()[0]
    size = sum(p.stat().st_size for p in Path(root).rglob("*.parquet")) / 1e9
    print(f"power_1hz rows: {n_rows:,} (duplicate seconds: {dup}); lake {size:.2f} GB; "
          f"catalog rebuild {st['seconds']:.3f} s")
    print(f"{'query':<52} {'duckdb s':>9} {'polars s':>9} {'ratio':>6} {'rows':>5}")
    for name, sql in QUERIES.items():
        td, out = best_of(lambda sql=sql: con.execute(sql).fetchall())
        tp, pout = best_of(lambda name=name: peer_polars(root, name))
        print(f"{name:<52} {td:>9.3f} {tp:>9.3f} {tp / td:>6.1f} {len(out):>5}")
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"peak RSS {peak:.0f} MB")


if __name__ == "__main__":
    main()
