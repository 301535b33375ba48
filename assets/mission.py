"""Per-mission assets (partitioned by ``<vehicle_id>.<mission_id>``)."""

import dagster as dg
import polars as pl

from assets.common import (
    ids,
    missions_partitions,
    schema_check,
    schema_check_spec,
    table_asset_metadata,
    table_description,
    table_metadata,
)
from mobility import pipeline, schemas
from mobility.clock import Alignment
from mobility.config import load_mission
from mobility.frames import fix_expr
from mobility.plots import exceedance_png, md_image, power_png
from resources import LakeResource, LandingResource

GROUP = "mission"


def _float_or_none(x):
    return None if x is None else float(x)


def _cfg(landing: LandingResource, v: str, m: str):
    mission = landing.mission(v, m)
    return mission, load_mission(mission.path / "mission.toml")


@dg.asset(description=table_description("gps_fixes"), metadata=table_asset_metadata("gps_fixes"),
          partitions_def=missions_partitions, group_name=GROUP, kinds={"polars", "parquet"},
          check_specs=[schema_check_spec("gps_fixes"),
                       dg.AssetCheckSpec("has_valid_fix", asset="gps_fixes", blocking=True,
                                         description="the mission has at least one valid fix (GGA quality > 0, or RMC status A)")])
def gps_fixes(context: dg.AssetExecutionContext, landing: LandingResource, lake: LakeResource):
    """Every receiver epoch of the mission's NMEA 0183 logs (CONTRACT §4 ``gps_fixes``)."""
    v, m = ids(context)
    mission, cfg = _cfg(landing, v, m)
    gps = pipeline.stage_gps(mission, cfg)
    lk = lake.lake()
    path = lk.write("gps_fixes", v, m, gps.fixes)
    lk.write("rejects_nmea", v, m, gps.rejects)
    lk.write("gps_meta", v, m, pipeline.gps_meta_row(gps))
    for w in gps.stats.get("warnings", []):
        context.log.warning(w)
    n_valid = gps.fixes.filter(fix_expr(gps.fixes)).height
    span = None
    if gps.fixes.height:
        span = (gps.fixes["utc"].max() - gps.fixes["utc"].min()).total_seconds()
    reasons = gps.rejects.group_by("reason").len().sort("len", descending=True)
    return dg.MaterializeResult(
        metadata=table_metadata(gps.fixes, path, rejects=gps.rejects.height, valid_fixes=n_valid,
                                span_s=span, rate_hz=gps.stats.get("rate_hz"),
                                rejects_by_reason=dict(zip(reasons["reason"], reasons["len"]))),
        check_results=[
            schema_check("gps_fixes", gps.fixes),
            dg.AssetCheckResult(check_name="has_valid_fix", asset_key="gps_fixes", passed=n_valid > 0,
                                metadata={"valid_fixes": n_valid}),
        ],
    )


@dg.asset(description=table_description("can_signals"), metadata=table_asset_metadata("can_signals"),
          partitions_def=missions_partitions, group_name=GROUP, kinds={"polars", "parquet"},
          check_specs=[schema_check_spec("can_signals")])
def can_signals(context: dg.AssetExecutionContext, landing: LandingResource, lake: LakeResource):
    """Decoded CAN signal samples (CONTRACT §4 ``can_signals``); empty for a mission without CAN."""
    v, m = ids(context)
    mission, cfg = _cfg(landing, v, m)
    lk = lake.lake()
    head: list[pl.DataFrame] = []

    def write_signals(chunks):  # the long table goes to the lake chunk by chunk (bounded memory)
        def peek(chunks):
            for c in chunks:
                if not head:
                    head.append(c.head(5))
                yield c
        return lk.write_chunks("can_signals", v, m, peek(chunks), schemas.CAN_SIGNALS)

    can = pipeline.stage_can(mission, cfg, write_signals=write_signals)
    path = lk.path("can_signals", v, m)
    sample = head[0] if head else can.signals
    lk.write("rejects_can", v, m, can.rejects)
    lk.write("can_inputs", v, m, can.inputs if can.inputs is not None else
             pl.DataFrame(schema={"t_log_s": pl.Float64, "input": pl.String, "value": pl.Float64}))
    lk.write("can_gnss", v, m, can.gnss_pairs if can.gnss_pairs is not None else
             pl.DataFrame(schema={"t_log_s": pl.Float64, "gnss_utc_s": pl.Float64}))
    lk.write("can_meta", v, m, pl.DataFrame({"frames": [can.n_frames],
                                             "start_utc": pl.Series([can.start_utc], dtype=schemas.UTC),
                                             "warnings": pl.Series([can.stats.get("warnings", [])],
                                                                   dtype=pl.List(pl.String))}))
    for w in can.stats.get("warnings", []):
        context.log.warning(w)
    md = table_metadata(sample, path, frames=can.n_frames, rejects=can.rejects.height, stats=can.stats)
    md["dagster/row_count"] = dg.MetadataValue.int(int(can.stats.get("n_signals", 0)))
    return dg.MaterializeResult(metadata=md, check_results=[schema_check("can_signals", sample)])


@dg.asset(description=table_description("rejects"), metadata=table_asset_metadata("rejects"),
          partitions_def=missions_partitions, group_name=GROUP, kinds={"polars", "parquet"},
          deps=[gps_fixes, can_signals], check_specs=[schema_check_spec("rejects")])
def rejects(context: dg.AssetExecutionContext, lake: LakeResource):
    """Every input line or frame not used, with the reason (NMEA and CAN together)."""
    v, m = ids(context)
    lk = lake.lake()
    df = pipeline.combine_rejects(lk.read("rejects_nmea", v, m), lk.read("rejects_can", v, m))
    path = lk.write("rejects", v, m, df)
    reasons = df.group_by("reason").len().sort("len", descending=True)
    return dg.MaterializeResult(
        metadata=table_metadata(df, path, by_reason=dict(zip(reasons["reason"].head(50), reasons["len"].head(50)))),
        check_results=[schema_check("rejects", df)],
    )


def _read(lk, table, v, m) -> pl.DataFrame:
    df = lk.read(table, v, m)
    return df.drop([c for c in ("vehicle_id", "mission_id") if c in df.columns])


@dg.asset(description=table_description("frames_1hz"), metadata=table_asset_metadata("frames_1hz"),
          partitions_def=missions_partitions, group_name=GROUP, kinds={"polars", "parquet"},
          deps=[gps_fixes, can_signals], check_specs=[schema_check_spec("frames_1hz")])
def frames_1hz(context: dg.AssetExecutionContext, landing: LandingResource, lake: LakeResource):
    """GPS kinematics and CAN channels on one 1 Hz UTC grid, with the clock and lag found."""
    v, m = ids(context)
    _, cfg = _cfg(landing, v, m)
    lk = lake.lake()
    fixes = _read(lk, "gps_fixes", v, m)
    inputs = _read(lk, "can_inputs", v, m)
    gnss = _read(lk, "can_gnss", v, m)
    meta = _read(lk, "can_meta", v, m)
    can = None
    if inputs.height:
        can = pipeline.CanStage(pl.DataFrame(), pl.DataFrame(), inputs, gnss if gnss.height else None,
                                {"n_frames": int(meta["frames"][0])}, meta["start_utc"][0])
    fr = pipeline.stage_frames(pipeline.GpsStage(fixes, pl.DataFrame(), {}), cfg, can)
    path = lk.write("frames_1hz", v, m, fr.frames)
    lk.write("mission_info", v, m, pipeline.info_table(fr.info))
    for w in fr.info.get("warnings", []):
        context.log.warning(w)
    return dg.MaterializeResult(
        metadata=table_metadata(fr.frames, path, info={k: (x if isinstance(x, int | float | str | bool) or x is None else str(x))
                                                        for k, x in fr.info.items()}),
        check_results=[schema_check("frames_1hz", fr.frames)],
    )


@dg.asset(description=table_description("power_1hz"), metadata=table_asset_metadata("power_1hz"),
          partitions_def=missions_partitions, group_name=GROUP, kinds={"polars", "parquet"},
          deps=[frames_1hz], check_specs=[schema_check_spec("power_1hz")])
def power_1hz(context: dg.AssetExecutionContext, landing: LandingResource, lake: LakeResource):
    """Power at the driven wheels per second, term by term, and the drivewheel power from CAN."""
    v, m = ids(context)
    mission, cfg = _cfg(landing, v, m)
    lk = lake.lake()
    frames = _read(lk, "frames_1hz", v, m)
    power = pipeline.stage_power(frames, cfg, pipeline.load_terrain_for(mission))
    path = lk.write("power_1hz", v, m, power)
    pos = power.filter(pl.col("p_mobility_kw") > 0)["p_mobility_kw"]
    md = table_metadata(power, path, avg_positive_kw=float(pos.mean()) if len(pos) else None,
                        max_kw=_float_or_none(power["p_mobility_kw"].max()) if power.height else None)
    try:  # a plot is a convenience: never fail the asset over it
        md["plot"] = dg.MetadataValue.md(md_image(power_png(power), "power by term"))
    except Exception as e:  # noqa: BLE001
        context.log.warning(f"power plot not made: {e}")
    return dg.MaterializeResult(
        metadata=md,
        check_results=[schema_check("power_1hz", power)],
    )


AGG_TABLES = ("duty_cycle", "exceedance", "mission_summary", "validation")


@dg.multi_asset(
    specs=[dg.AssetSpec(t, deps=[frames_1hz, power_1hz], group_name=GROUP, kinds={"polars", "parquet"},
                        description=table_description(t), metadata=table_asset_metadata(t))
           for t in AGG_TABLES],
    partitions_def=missions_partitions,
    check_specs=[schema_check_spec(t) for t in AGG_TABLES],
)
def mission_aggregates(context: dg.AssetExecutionContext, landing: LandingResource, lake: LakeResource):
    """Duty cycle, exceedance curve, mission summary and validation statistics of one mission."""
    v, m = ids(context)
    _, cfg = _cfg(landing, v, m)
    lk = lake.lake()
    frames = _read(lk, "frames_1hz", v, m)
    power = _read(lk, "power_1hz", v, m)
    info = pipeline.info_from_table(_read(lk, "mission_info", v, m))
    aggs = pipeline.stage_aggregates(frames, power, cfg, Alignment.from_dict(info) if info else None, info)
    for t in AGG_TABLES:
        path = lk.write(t, v, m, aggs[t])
        md = table_metadata(aggs[t], path)
        if t == "exceedance" and aggs[t].height:
            try:
                md["plot"] = dg.MetadataValue.md(md_image(exceedance_png({m: aggs[t]}), "exceedance"))
            except Exception as e:  # noqa: BLE001
                context.log.warning(f"exceedance plot not made: {e}")
        yield dg.MaterializeResult(asset_key=t, metadata=md,
                                   check_results=[schema_check(t, aggs[t])])


@dg.asset(description=table_description("missions"), metadata=table_asset_metadata("missions"),
          partitions_def=missions_partitions, group_name=GROUP, kinds={"polars", "parquet"},
          deps=[gps_fixes, can_signals, rejects, frames_1hz], check_specs=[schema_check_spec("missions")])
def missions(context: dg.AssetExecutionContext, landing: LandingResource, lake: LakeResource):
    """The raw-file registry: one row per mission with its files (kind, bytes, SHA-256) and counts."""
    v, m = ids(context)
    mission = landing.mission(v, m, hash=True)
    cfg = load_mission(mission.path / "mission.toml")
    lk = lake.lake()
    fixes = _read(lk, "gps_fixes", v, m)
    meta = _read(lk, "can_meta", v, m)
    rej = _read(lk, "rejects", v, m)
    gps_meta = _read(lk, "gps_meta", v, m)
    info = pipeline.info_from_table(_read(lk, "mission_info", v, m))

    def listed(df):
        return {"warnings": df["warnings"][0].to_list()} if df.height and "warnings" in df.columns \
            and df["warnings"][0] is not None else {}

    row = pipeline.missions_row(mission, cfg, fixes=fixes,
                                can_frames=int(meta["frames"][0]) if meta.height else 0,
                                rejects=rej.height,
                                warnings=pipeline.mission_warnings(listed(gps_meta), listed(meta), info))
    path = lk.write("missions", v, m, row)
    return dg.MaterializeResult(metadata=table_metadata(row, path, fingerprint=mission.fingerprint,
                                                        files=len(mission.files)),
                                check_results=[schema_check("missions", row)])


MISSION_ASSETS = [gps_fixes, can_signals, rejects, frames_1hz, power_1hz, mission_aggregates, missions]
