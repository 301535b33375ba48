"""The DuckDB catalog of the lake (CONTRACT.md §4): ``<lake>/fleet.duckdb``.

It holds no data, only views:

- one view per lake table, ``SELECT * FROM read_parquet('<lake>/<table>/*/*/data.parquet',
  union_by_name=true, hive_partitioning=false)``. ``vehicle_id`` and ``mission_id`` come from the
  files' own columns (the lake writer puts them there), not from the folder names. A view stores its
  absolute glob, so **a new mission's files are seen by the next query without any rebuild**; a
  rebuild is needed only when a table gets its first file (or a new table appears).
- a table of ``mobility.schemas.TABLES`` (or ``missions``) with no file yet gets an **empty view
  with the schema's columns** (zero rows), so SQL written against it and the fleet views below
  always bind. It starts showing rows after the next rebuild.
- fleet views, time-weighted (shares are Σ seconds of a bin / Σ seconds of the group, never an
  average of per-mission shares):

  * ``fleet_duty_cycle_by_vehicle``: vehicle_id, vehicle_type, bin_lo_kw, bin_hi_kw, seconds,
    share, missions.
  * ``fleet_duty_cycle_by_vehicle_type``: vehicle_type, bin_lo_kw, bin_hi_kw, seconds, share,
    vehicles, missions.
  * ``fleet_duty_cycle_by_site``: site, bin_lo_kw, bin_hi_kw, seconds, share, vehicles, missions.
  * ``fleet_mission_summary``: every mission_summary column plus vehicle_type and site.

  ``duty_cycle`` is joined with ``missions`` on (vehicle_id, mission_id) with a LEFT JOIN; a
  mission without a ``missions`` row (or without a value) counts as vehicle_type / site
  ``'unknown'``. Missions whose bins differ (different vehicle classes) fall into different
  (bin_lo_kw, bin_hi_kw) rows; compare duty cycles within one vehicle type.

:func:`ensure_catalog` rebuilds only when a table got its first file (O(tables), not O(fleet)): call
it after each mission. :func:`rebuild_catalog` always rebuilds (DuckDB reads every file's footer to
bind the union_by_name views, so it grows with the fleet).

The catalog is built in a temporary file beside ``fleet.duckdb`` and moved onto it with
``os.replace``: a reader holding a read-only connection to the old file keeps working (it holds the
old inode); new connections see the new file. Open it with :func:`connect` (read-only; it attaches
the file to a fresh in-memory database, so a process that already had the old catalog open does not
get DuckDB's cached instance of the old file).

For an fsspec (remote) lake the catalog is built locally and uploaded; :func:`connect` downloads it
and registers the lake's fsspec filesystem with DuckDB so the views can read the remote files.
"""
from __future__ import annotations

import os
import shutil
import tempfile
import time

import duckdb

from mobility.io import temp_path
from mobility.lake import Lake, check_table
from mobility.schemas import TABLES

CATALOG_FILE = "fleet.duckdb"

# Columns of the `missions` table that the fleet views need (written by the ingest stage).
MISSIONS_MIN = {
    "vehicle_type": "VARCHAR",
    "site": "VARCHAR",
    "start_utc": "TIMESTAMP",
    "end_utc": "TIMESTAMP",
    "status": "VARCHAR",
}

_PL_TO_DUCK = {
    "String": "VARCHAR", "Float64": "DOUBLE", "Float32": "FLOAT", "Int64": "BIGINT",
    "Int32": "INTEGER", "Int16": "SMALLINT", "Int8": "TINYINT", "UInt32": "UINTEGER",
    "UInt64": "UBIGINT", "UInt16": "USMALLINT", "UInt8": "UTINYINT", "Boolean": "BOOLEAN",
    "Datetime": "TIMESTAMP", "Date": "DATE",
}


def _duck_type(dtype) -> str:
    return _PL_TO_DUCK.get(type(dtype).__name__ if not isinstance(dtype, type) else dtype.__name__,
                           "VARCHAR")


def _q(s: str) -> str:
    return "'" + s.replace("'", "''") + "'"


def _empty_schema(table: str) -> dict[str, str] | None:
    if table in TABLES:
        return {c: _duck_type(t) for c, t in TABLES[table].items()}
    if table == "missions":
        return dict(MISSIONS_MIN)
    return None


def _empty_view_sql(table: str, cols: dict[str, str]) -> str:
    sel = ", ".join(
        [f"CAST(NULL AS VARCHAR) AS {c}" for c in ("vehicle_id", "mission_id")]
        + [f'CAST(NULL AS {t}) AS "{c}"' for c, t in cols.items()]
    )
    return f"CREATE VIEW {table} AS SELECT {sel} WHERE false"


def _col_or_unknown(cols: set[str], name: str) -> str:
    return f"coalesce(m.{name}, 'unknown')" if name in cols else "'unknown'"


def _fleet_views(con: duckdb.DuckDBPyConnection) -> list[str]:
    mcols = {r[0] for r in con.execute("DESCRIBE missions").fetchall()}
    vtype = _col_or_unknown(mcols, "vehicle_type")
    site = _col_or_unknown(mcols, "site")
    pick = ", ".join(
        ["vehicle_id", "mission_id"]
        + [f"any_value({c}) AS {c}" for c in ("vehicle_type", "site") if c in mcols]
    )
    # one row per mission even if a missions file were to hold several
    con.execute(f"CREATE VIEW _missions_one AS SELECT {pick} FROM missions GROUP BY vehicle_id, mission_id")
    base = (
        f"SELECT d.vehicle_id, d.mission_id, {vtype} AS vehicle_type, {site} AS site, "
        "d.bin_lo_kw, d.bin_hi_kw, d.seconds FROM duty_cycle d "
        "LEFT JOIN _missions_one m ON d.vehicle_id = m.vehicle_id AND d.mission_id = m.mission_id"
    )
    con.execute(f"CREATE VIEW _duty_cycle_joined AS {base}")
    views = []

    def grouped(name: str, keys: list[str], extra: str) -> None:
        k = ", ".join(keys)
        con.execute(
            f"CREATE VIEW {name} AS SELECT {k}, {extra}bin_lo_kw, bin_hi_kw, sum(seconds) AS seconds, "
            f"sum(seconds) / nullif(sum(sum(seconds)) OVER (PARTITION BY {k}), 0) AS share, "
            f"count(DISTINCT vehicle_id) AS vehicles, count(DISTINCT mission_id || '/' || vehicle_id) AS missions "
            f"FROM _duty_cycle_joined GROUP BY {k}, bin_lo_kw, bin_hi_kw"
        )
        views.append(name)

    grouped("fleet_duty_cycle_by_vehicle", ["vehicle_id"], "any_value(vehicle_type) AS vehicle_type, ")
    grouped("fleet_duty_cycle_by_vehicle_type", ["vehicle_type"], "")
    grouped("fleet_duty_cycle_by_site", ["site"], "")
    con.execute(
        f"CREATE VIEW fleet_mission_summary AS SELECT s.*, {vtype} AS vehicle_type, {site} AS site "
        "FROM mission_summary s LEFT JOIN _missions_one m "
        "ON s.vehicle_id = m.vehicle_id AND s.mission_id = m.mission_id"
    )
    views.append("fleet_mission_summary")
    return views


def rebuild_catalog(lake_root: str, tables: list[str] | None = None) -> dict:
    """(Re)build ``<lake>/fleet.duckdb`` atomically; returns ``{"path", "views", "empty_views",
    "fleet_views", "seconds"}``.

    ``tables``: the tables to give views (default: every table folder in the lake plus every table
    of CONTRACT §4, so the fleet views always exist).
    """
    t0 = time.perf_counter()
    lake = Lake(lake_root)
    if tables is None:
        names = sorted(set(lake.tables()) | set(TABLES) | {"missions"})
    else:
        names = sorted({check_table(t) for t in tables} | {"duty_cycle", "missions", "mission_summary"})
    if lake.remote:
        workdir = tempfile.mkdtemp(prefix="fleet-catalog-")
        tmp = os.path.join(workdir, CATALOG_FILE)
    else:
        os.makedirs(lake.root, exist_ok=True)
        workdir = None
        tmp = str(temp_path(os.path.join(lake.root, CATALOG_FILE)))
    views, empty = [], []
    try:
        con = duckdb.connect(tmp)
        try:
            if lake.remote:
                con.register_filesystem(lake.fs)
            for t in names:
                has_files = lake.has_files(t)
                if has_files:
                    con.execute(
                        f"CREATE VIEW {t} AS SELECT * FROM read_parquet({_q(lake.glob(t))}, "
                        "union_by_name=true, hive_partitioning=false)"
                    )
                    views.append(t)
                else:
                    cols = _empty_schema(t)
                    if cols is None:
                        continue
                    con.execute(_empty_view_sql(t, cols))
                    empty.append(t)
            fleet = _fleet_views(con)
            con.execute("CREATE TABLE _catalog (view VARCHAR, has_files BOOLEAN)")
            con.executemany("INSERT INTO _catalog VALUES (?, ?)",
                            [(t, True) for t in views] + [(t, False) for t in empty])
            con.execute("CHECKPOINT")
        finally:
            con.close()
        final = f"{lake.root}/{CATALOG_FILE}"
        if lake.remote:
            lake.fs.put(tmp, final)
        else:
            os.replace(tmp, final)
    finally:
        if workdir:
            shutil.rmtree(workdir, ignore_errors=True)
        elif os.path.exists(tmp):
            os.remove(tmp)
        for suffix in (".wal",):
            if os.path.exists(tmp + suffix):
                os.remove(tmp + suffix)
    return {
        "path": final,
        "views": views + empty,
        "empty_views": empty,
        "fleet_views": fleet,
        "seconds": time.perf_counter() - t0,
    }


def ensure_catalog(lake_root: str) -> dict | None:
    """Rebuild the catalog only if it is missing or a table got its first file (or lost its last
    one) since it was built: O(number of tables), independent of the fleet size. Returns the
    rebuild's stats, or None when the catalog was current. This is what a pipeline calls after each
    mission (a full :func:`rebuild_catalog` reads every file's footer, O(fleet))."""
    lake = Lake(lake_root)
    path = f"{lake.root}/{CATALOG_FILE}"
    if lake.remote or not os.path.isfile(path):
        return rebuild_catalog(lake_root)
    try:
        con = duckdb.connect()
        con.execute(f"ATTACH {_q(path)} AS fleet (READ_ONLY)")
        built = dict(con.execute("SELECT view, has_files FROM fleet._catalog").fetchall())
        con.close()
    except duckdb.Error:
        return rebuild_catalog(lake_root)
    now = {t: lake.has_files(t) for t in set(lake.tables()) | set(built)}
    if any(now.get(t, False) != built.get(t, False) for t in now):
        return rebuild_catalog(lake_root)
    return None


def connect(lake_root: str) -> duckdb.DuckDBPyConnection:
    """A read-only SQL session on the lake's catalog (``USE fleet``: the views are unqualified)."""
    lake = Lake(lake_root)
    con = duckdb.connect()
    if lake.remote:
        local = os.path.join(tempfile.mkdtemp(prefix="fleet-catalog-"), CATALOG_FILE)
        lake.fs.get(f"{lake.root}/{CATALOG_FILE}", local)
        con.register_filesystem(lake.fs)
        path = local
    else:
        path = os.path.join(lake.root, CATALOG_FILE)
        if not os.path.isfile(path):
            raise FileNotFoundError(f"{path}: no catalog yet (run rebuild_catalog)")
    con.execute(f"ATTACH {_q(path)} AS fleet (READ_ONLY)")
    con.execute("USE fleet")
    return con
