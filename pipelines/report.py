"""A short Markdown report of the fleet database (what `mobility demo` points to)."""
from pathlib import Path

import duckdb

from mobility.io import atomic_write_bytes, atomic_write_text
from mobility.markdown import markdown_table


def _md(con, sql: str) -> str:
    cur = con.execute(sql)
    cols = [d[0] for d in cur.description]
    rows = cur.fetchall()

    def fmt(v):
        if v is None:
            return ""
        if isinstance(v, float):
            return f"{v:.3g}" if abs(v) < 1000 else f"{v:.0f}"
        return str(v)

    return markdown_table(cols, rows, fmt)


QUERIES = {
    "Missions": """
        select m.vehicle_id, m.mission_id, m.vehicle_type, m.site, m.status, m.gps_epochs, m.can_frames,
               m.rejects, s.maneuver_time_h, s.distance_km, s.avg_positive_power_kw,
               s.avg_positive_power_sigma_kw as "± avg+ kW", s.share_positive,
               s.peak20_avg_positive_kw, s.positive_energy_kwh, s.positive_energy_sigma_kwh as "± E+ kWh",
               s.negative_energy_kwh, s.negative_energy_sigma_kwh as "± E- kWh"
        from missions m left join mission_summary s using (vehicle_id, mission_id) order by 1, 2""",
    "Validation against measured drivewheel power (whole mission)": """
        select vehicle_id, mission_id, n, avg_pred_kw, avg_meas_kw, avg_pos_pred_kw, avg_pos_meas_kw,
               ape_avg_positive, share_pos_pred, share_pos_meas, rmse_kw, cv_rmse, aape, r2,
               slope_through_origin, corr_abs_err_hdop
        from validation where segment = 'all' order by 1, 2""",
    "Fleet duty cycle by vehicle type (share of time per power bin)": """
        select * from fleet_duty_cycle_by_vehicle_type order by 1, 2""",
    "Energy per km by site": """
        select coalesce(m.site, '(none)') as site, sum(s.positive_energy_kwh) / nullif(sum(s.distance_km), 0)
               as positive_kwh_per_km, sum(s.negative_energy_kwh) / nullif(sum(s.distance_km), 0)
               as negative_kwh_per_km, sum(s.distance_km) as km
        from mission_summary s join missions m using (vehicle_id, mission_id) group by 1 order by 1""",
}


def write_report(lake: str | Path) -> Path:
    lake = Path(lake)
    from mobility.catalog import connect

    con = connect(str(lake))
    parts = ["# mobility-power fleet report", "",
             f"Lake: `{lake}`; catalog: `{lake / 'fleet.duckdb'}` (open read-only).", ""]
    for title, sql in QUERIES.items():
        parts.append(f"## {title}\n")
        try:
            parts.append(_md(con, sql))
        except duckdb.Error as e:
            parts.append(f"(not available: {str(e).splitlines()[0]})")
        parts.append("")
    try:  # "percent of time power greater than" curves (thesis Fig. 55/60-63), one per mission
        import polars as pl

        from mobility.plots import exceedance_png

        ex = con.sql("select e.vehicle_id, e.mission_id, m.vehicle_type, m.site, e.p_kw, e.share_greater "
                     "from exceedance e join missions m using (vehicle_id, mission_id) "
                     "order by 1, 2, 5").pl()
        parts.append("## Percent of time power greater than\n")
        for vtype in sorted(ex["vehicle_type"].unique().drop_nulls().to_list()):
            sub = ex.filter(pl.col("vehicle_type") == vtype)
            curves = {f"{v} / {m}" + (f" ({site})" if site else ""): g
                      for (v, m, site), g in sub.group_by(["vehicle_id", "mission_id", "site"],
                                                          maintain_order=True)}
            png = lake / f"report_exceedance_{vtype}.png"
            atomic_write_bytes(png, exceedance_png(curves, title=vtype))
            parts.append(f"![{vtype}]({png.name})\n")
    except Exception as e:  # the plots are a convenience; the tables above are the report
        parts.append(f"(plots not available: {e})")
    con.close()
    return atomic_write_text(lake / "report.md", "\n".join(parts))
