"""The Dagster code location: assets, checks, resources, the landing sensor, the roll-up schedule
and the jobs. ``dagster dev`` in the project root loads this (see workspace.yaml)."""

import json
import os
import time
from pathlib import Path

import dagster as dg

from assets.common import missions_partitions
from assets.fleet import fleet_catalog
from assets.mission import MISSION_ASSETS
from mobility.config import split_partition_key
from mobility.landing import Mission, check_lake_outside_landing, scan_landing
from pipelines.ingest import MISSION_TIMEOUT_S, error_message, record_failure
from resources import LakeResource, LandingResource, build_resources

MAX_RUNS_PER_TICK = int(os.environ.get("MOBILITY_MAX_RUNS_PER_TICK", "10"))

mission_job = dg.define_asset_job(
    "ingest_mission",
    selection=dg.AssetSelection.assets(*MISSION_ASSETS),
    partitions_def=missions_partitions,
    executor_def=dg.in_process_executor,  # steps are short and sequential: no process per step
    description="Everything of one mission: raw files to per-term power and duty cycles.",
    # a run longer than this is failed by the daemon's run monitoring (.dagster_home/dagster.yaml)
    tags={"dagster/max_runtime": str(int(MISSION_TIMEOUT_S))} if MISSION_TIMEOUT_S > 0 else None,
)

fleet_rollup_job = dg.define_asset_job(
    "fleet_rollup",
    selection=dg.AssetSelection.assets(fleet_catalog),
    description="Rebuild the DuckDB catalog (views over the lake, fleet duty-cycle views).",
)

_hash_cache: dict = {}


@dg.sensor(job=mission_job, minimum_interval_seconds=30, default_status=dg.DefaultSensorStatus.RUNNING)
def landing_sensor(context: dg.SensorEvaluationContext, landing: LandingResource, lake: LakeResource):
    """Scan the landing folder; add new missions as partitions; request a run for each new or
    changed mission (run key = partition key + fingerprint of the files' sizes and SHA-256), at most
    MOBILITY_MAX_RUNS_PER_TICK per tick so a large archive does not flood the instance. A lake
    inside the landing (or the reverse) stops the sensor with one line."""
    check_lake_outside_landing(landing.root, lake.root)
    seen: dict[str, str] = json.loads(context.cursor) if context.cursor else {}
    scan = scan_landing(landing.root, hash_cache=_hash_cache)
    for problem in scan.problems:
        context.log.warning(problem)
    existing = set(context.instance.get_dynamic_partitions(missions_partitions.name))
    new_keys = [m.key for m in scan.missions if m.key not in existing]
    requests = []
    for mission in scan.missions:
        fp = mission.fingerprint
        if seen.get(mission.key) == fp:
            continue
        if len(requests) >= MAX_RUNS_PER_TICK:
            break
        requests.append(dg.RunRequest(run_key=f"{mission.key}:{fp}", partition_key=mission.key,
                                      tags={"mobility/fingerprint": fp}))
        seen[mission.key] = fp
    return dg.SensorResult(
        run_requests=requests,
        dynamic_partitions_requests=[missions_partitions.build_add_request(new_keys)] if new_keys else [],
        cursor=json.dumps(seen, sort_keys=True),
    )


@dg.run_status_sensor(run_status=dg.DagsterRunStatus.SUCCESS, monitored_jobs=[mission_job],
                      request_job=fleet_rollup_job, default_status=dg.DefaultSensorStatus.RUNNING,
                      minimum_interval_seconds=30)
def catalog_after_ingest(context: dg.RunStatusSensorContext):
    """After a mission run succeeds, rebuild the catalog (at most one rebuild a minute: the run key
    is the minute), so a table's first mission shows up in SQL without waiting for the schedule."""
    minute = int(time.time() // 60)
    return dg.RunRequest(run_key=f"catalog-{minute}")


@dg.run_failure_sensor(monitored_jobs=[mission_job], request_job=fleet_rollup_job,
                       default_status=dg.DefaultSensorStatus.RUNNING, minimum_interval_seconds=30)
def mission_failed(context: dg.RunFailureSensorContext, landing: LandingResource, lake: LakeResource):
    """A mission run failed (bad input, any exception, the run's time limit): write the mission's
    ``missions`` row with status 'error' and the one-line message, as ``mobility ingest`` does, and
    rebuild the catalog (the other missions are not affected)."""
    key = context.partition_key or context.dagster_run.tags.get("dagster/partition")
    if not key:
        return dg.SkipReason("failed run without a mission partition")
    v, m = split_partition_key(key)
    where = Path(landing.root) / v / m
    events = context.get_step_failure_events()
    msg = error_message(events, where) if events else \
        f"{where}: run failed: {context.failure_event.message or 'no step failed'}"
    problem = record_failure(lake.root, Mission(v, m, where), msg.splitlines()[0])
    if problem:
        context.log.error(problem)
    return dg.RunRequest(run_key=f"catalog-after-failure-{context.dagster_run.run_id}")


fleet_rollup_schedule = dg.ScheduleDefinition(
    name="fleet_rollup_hourly", job=fleet_rollup_job, cron_schedule="0 * * * *",
    default_status=dg.DefaultScheduleStatus.RUNNING,
    description="Hourly: rebuild the fleet catalog over all missions ingested so far.",
)


def make_definitions(landing: str | None = None, lake: str | None = None) -> dg.Definitions:
    return dg.Definitions(
        assets=[*MISSION_ASSETS, fleet_catalog],
        resources=build_resources(landing, lake),
        sensors=[landing_sensor, catalog_after_ingest, mission_failed],
        schedules=[fleet_rollup_schedule],
        jobs=[mission_job, fleet_rollup_job],
    )


defs = make_definitions()
