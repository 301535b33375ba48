"""In-process ingestion of a landing folder through the Dagster assets (``mobility ingest``).

Each new or changed mission (fingerprint of its files differs from the one in the lake's
``missions`` table) is added as a partition and materialised with every per-mission asset; the
catalog is rebuilt once at the end. A mission that fails (bad input) gets a ``missions`` row with
``status = "error"`` and the message, and the others go on. Uses the instance in ``$DAGSTER_HOME``
when that is set (so the UI shows the runs), else a temporary one.
"""
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import dagster as dg
import polars as pl

from assets.common import missions_partitions
from assets.fleet import fleet_catalog
from assets.mission import MISSION_ASSETS
from mobility.config import load_mission
from mobility.errors import InputError
from mobility.lake import Lake
from mobility.landing import scan_landing
from mobility.markdown import markdown_table
from mobility.pipeline import missions_row
from resources import build_resources


@dataclass
class IngestSummary:
    lake: str
    done: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    failed: dict[str, str] = field(default_factory=dict)
    problems: list[str] = field(default_factory=list)
    seconds: float = 0.0

    def table(self) -> str:
        lines = [f"ingested {len(self.done)} mission(s), unchanged {len(self.skipped)}, "
                 f"failed {len(self.failed)}, in {self.seconds:.1f} s -> {self.lake}"]
        try:
            from mobility.catalog import connect

            db = Path(self.lake) / "fleet.duckdb"
            if db.exists():
                con = connect(self.lake)
                rows = con.execute("""
                    select s.vehicle_id, s.mission_id, m.vehicle_type, coalesce(m.site, '') as site,
                           round(s.maneuver_time_h, 2) as hours, round(s.distance_km, 1) as km,
                           round(s.avg_positive_power_kw, 1) as avg_pos_kw,
                           round(s.peak20_avg_positive_kw, 1) as peak20_kw,
                           round(s.positive_energy_kwh, 2) as e_pos_kwh,
                           round(s.negative_energy_kwh, 2) as e_neg_kwh,
                           round(v.ape_avg_positive * 100, 1) as ape_pct
                    from mission_summary s join missions m using (vehicle_id, mission_id)
                    left join (select * from validation where segment = 'all') v
                      using (vehicle_id, mission_id)
                    order by 1, 2""").fetchall()
                cols = ["vehicle", "mission", "type", "site", "h", "km", "avg+ kW", "peak20 kW",
                        "E+ kWh", "E- kWh", "err avg+ %"]
                con.close()
                if rows:
                    lines.append(markdown_table(cols, rows, lambda x: "" if x is None else str(x), align=True))
        except Exception as e:  # the summary is a convenience; never hide the ingest result
            lines.append(f"(summary table unavailable: {e})")
        for k, msg in self.failed.items():
            lines.append(f"FAILED {k}: {msg}")
        return "\n".join(lines)


# Dagster logs a failed step's whole traceback at ERROR; ingest reports each failure on one line
# itself, so the console logger stays quiet unless asked (MOBILITY_LOG_LEVEL=INFO, DEBUG, ...).
LOG_LEVEL = os.environ.get("MOBILITY_LOG_LEVEL", "CRITICAL")
QUIET = {"loggers": {"console": {"config": {"log_level": LOG_LEVEL}}}}


def _error_message(result) -> str:
    for ev in result.all_events:
        if ev.is_step_failure:
            err = ev.event_specific_data.error
            while err.cause is not None:
                err = err.cause
            msg = err.message.strip().splitlines()[-1] if err.message.strip() else err.cls_name
            return msg.split(": ", 1)[1] if msg.startswith(("mobility.errors.InputError", "InputError")) else msg
    return "run failed"


def _instance() -> dg.DagsterInstance:
    if os.environ.get("DAGSTER_HOME"):
        return dg.DagsterInstance.get()
    return dg.DagsterInstance.ephemeral()


def ingest(landing: str | Path, lake: str | Path, *, force: bool = False, progress: bool = True,
           instance: dg.DagsterInstance | None = None) -> IngestSummary:
    t0 = time.time()
    landing, lake = str(landing), str(lake)
    summary = IngestSummary(lake=lake)
    scan = scan_landing(landing)
    summary.problems = scan.problems
    for p in scan.problems:
        print(f"mobility: skipped: {p}", file=sys.stderr)
    lk = Lake(lake)
    todo = []
    for m in scan.missions:
        if not force:
            try:
                old = lk.read("missions", m.vehicle_id, m.mission_id)
                if old.height and old["fingerprint"][0] == m.fingerprint and old["status"][0] == "ok":
                    summary.skipped.append(m.key)
                    continue
            except Exception:
                pass
        todo.append(m)
    instance = instance or _instance()
    resources = build_resources(landing, lake)
    if todo:
        instance.add_dynamic_partitions(missions_partitions.name,
                                        [m.key for m in todo if not instance.has_dynamic_partition(
                                            missions_partitions.name, m.key)])
    bar = None
    if progress and todo:
        from tqdm import tqdm

        bar = tqdm(total=len(todo), unit="mission", file=sys.stderr, dynamic_ncols=True)
    for m in todo:
        if bar:
            bar.set_description(m.key)
        try:
            res = dg.materialize(MISSION_ASSETS, partition_key=m.key, resources=resources,
                                 instance=instance, raise_on_error=False, run_config=QUIET)
            ok = res.success
            msg = None if ok else _error_message(res)
        except InputError as e:
            ok, msg = False, str(e)
        if ok:
            summary.done.append(m.key)
        else:
            summary.failed[m.key] = msg
            try:
                cfg = load_mission(m.path / "mission.toml")
            except InputError:
                cfg = None
            from mobility.landing import scan_mission

            full = scan_mission(m.path, m.vehicle_id, m.mission_id)
            lk.write("missions", m.vehicle_id, m.mission_id,
                     missions_row(full, cfg, status="error", error=msg))
        if bar:
            bar.update(1)
    if bar:
        bar.close()
    dg.materialize([fleet_catalog], resources=resources, instance=instance, run_config=QUIET)
    summary.seconds = time.time() - t0
    return summary


def failed_missions(lake: str) -> pl.DataFrame:
    from mobility.catalog import connect

    con = connect(lake)
    try:
        return con.sql("select vehicle_id, mission_id, error from missions where status != 'ok'").pl()
    finally:
        con.close()
