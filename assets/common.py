"""Shared pieces for the asset definitions: the missions partitions, table metadata, schema checks."""

import dagster as dg
import polars as pl

from mobility import schemas
from mobility.config import split_partition_key
from mobility.markdown import markdown_table

missions_partitions = dg.DynamicPartitionsDefinition(name="missions")


def ids(context: dg.AssetExecutionContext) -> tuple[str, str]:
    """(vehicle_id, mission_id) from the partition key, validated before reaching any path."""
    return split_partition_key(context.partition_key)


def md_preview(df: pl.DataFrame, n: int = 5, max_cols: int = 12) -> dg.MetadataValue:
    cols = df.columns[:max_cols]
    head = df.head(n).select(cols)

    def fmt(v):
        if isinstance(v, float):
            return f"{v:.4g}"
        s = str(v)
        return s if len(s) <= 40 else s[:37] + "..."

    return dg.MetadataValue.md(markdown_table(cols, head.iter_rows(), fmt))


def table_metadata(df: pl.DataFrame, path: str | None = None, **extra) -> dict:
    md = {"dagster/row_count": dg.MetadataValue.int(df.height), "preview": md_preview(df)}
    if path:
        md["path"] = dg.MetadataValue.path(path)
    for k, v in extra.items():
        if isinstance(v, dict | list):
            md[k] = dg.MetadataValue.json(v)
        elif isinstance(v, bool | int):
            md[k] = dg.MetadataValue.int(int(v)) if not isinstance(v, bool) else dg.MetadataValue.bool(v)
        elif isinstance(v, float):
            md[k] = dg.MetadataValue.float(v)
        elif v is not None:
            md[k] = dg.MetadataValue.text(str(v))
    return md


def column_schema(table: str) -> dg.TableSchema:
    """The table's columns as a Dagster column schema (``dagster/column_schema``), from
    ``mobility.schemas``: name, DuckDB type, and the unit with the description."""
    spec = schemas.SPECS[table]
    cols = [dg.TableColumn("vehicle_id", "VARCHAR", description="vehicle (the partition key's first part)"),
            dg.TableColumn("mission_id", "VARCHAR", description="mission (the partition key's second part)")]
    for c in spec.columns:
        unit = f"[{c.unit}] " if c.unit else ""
        extra = "" if c.required else " (beyond the contract: present where the code has it)"
        cols.append(dg.TableColumn(c.name, schemas.duckdb_type(c.dtype), description=f"{unit}{c.description}{extra}"))
    return dg.TableSchema(columns=cols)


def table_description(table: str) -> str:
    """An asset's description from the table's metadata, with where to read more."""
    spec = schemas.SPECS[table]
    return (f"{spec.description} One row per {spec.row}."
            + (f" Rows that count: {spec.counts}" if spec.counts else "")
            + f" Columns, units and keys: docs/SCHEMA.md, section `{table}`.")


def table_asset_metadata(table: str) -> dict:
    """Definition-time metadata of a table asset: its column schema and the lake table it fills."""
    return {"dagster/column_schema": column_schema(table), "mobility/table": table}


def schema_check_spec(asset: str, table: str | None = None) -> dg.AssetCheckSpec:
    table = table or asset
    return dg.AssetCheckSpec(
        "schema" if table == asset else f"schema_{table}", asset=asset, blocking=True,
        description=f"`{table}` has every contract column with its dtype (docs/SCHEMA.md); a "
                    "column the docs do not describe is a warning")


def schema_check(table: str, df: pl.DataFrame, asset: str | None = None) -> dg.AssetCheckResult:
    """PUDL-style check generated from the table's metadata (``mobility.schemas``): the contract
    columns present, every documented column with its dtype (failure, blocking); columns the
    metadata does not describe fail with severity WARN (not blocking)."""
    asset = asset or table
    r = schemas.check_frame(table, df)
    severity = dg.AssetCheckSeverity.ERROR if not r.ok else dg.AssetCheckSeverity.WARN
    return dg.AssetCheckResult(
        check_name="schema" if table == asset else f"schema_{table}", asset_key=asset,
        passed=r.ok and not r.undocumented, severity=severity,
        metadata={"missing": dg.MetadataValue.json(r.missing),
                  "wrong_dtype": dg.MetadataValue.json(r.wrong_dtype),
                  "undocumented": dg.MetadataValue.json(r.undocumented)},
    )
