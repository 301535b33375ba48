"""Compare the tables of two lakes, value by value (used to show that a refactor changes nothing).

    python scripts/compare_lakes.py BASE_LAKE NEW_LAKE [--tables a,b] [--rtol 1e-9] [--ignore-extra-columns]

A table is read from, in this order: a Delta table (``<lake>/<table>/_delta_log``: its published rows,
through ``mobility.lake.Lake.read_table``), hive-partitioned
Parquet files under ``<lake>/<table>/``, or the view of that name in ``<lake>/fleet.duckdb``. Rows
are sorted by every column that is not floating point (nor nested), then by the floating point ones
(ties: rows of one key compare as a set, whatever order the files were read in), then compared
column by column:
floats within ``rtol`` (relative) or 1e-12 (absolute), NaN equal to NaN, NULL equal to NULL.
Prints one line per table and exits 1 if any table differs (rows, values, or columns missing from
NEW; columns only in NEW are listed and count as a difference unless --ignore-extra-columns).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import polars as pl

# columns that legitimately differ between two ingests of the same inputs
VOLATILE = {"ingested_at", "ingest_id", "version", "run_id", "path", "plot_path", "_version"}


def tables_of(lake: Path) -> set[str]:
    names = {p.name for p in lake.iterdir() if p.is_dir() and not p.name.startswith((".", "_"))}
    cat = lake / "fleet.duckdb"
    if cat.exists():
        import duckdb

        con = duckdb.connect(str(cat), read_only=True)
        try:
            names |= {r[0] for r in con.execute(
                "select table_name from information_schema.tables where table_schema = 'main'").fetchall()}
        finally:
            con.close()
    return {n for n in names if not n.startswith(("fleet_", "_"))}


def load(lake: Path, table: str) -> pl.DataFrame | None:
    d = lake / table
    if (d / "_delta_log").is_dir():
        from mobility.lake import Lake

        return Lake(str(lake)).read_table(table)
    if d.is_dir():
        files = sorted(d.rglob("*.parquet"))
        if files:
            return pl.concat([pl.read_parquet(f, hive_partitioning=False) for f in files], how="diagonal_relaxed")
    cat = lake / "fleet.duckdb"
    if cat.exists():
        import duckdb

        con = duckdb.connect(str(cat), read_only=True)
        try:
            return pl.from_arrow(con.sql(f'select * from "{table}"').to_arrow_table())
        except duckdb.Error:
            return None
        finally:
            con.close()
    return None


def _is_float(dt: pl.DataType) -> bool:
    return dt in (pl.Float32, pl.Float64)


def compare(base: pl.DataFrame, new: pl.DataFrame, rtol: float, ignore_extra: bool) -> list[str]:
    problems = []
    bcols = [c for c in base.columns if c not in VOLATILE]
    ncols = [c for c in new.columns if c not in VOLATILE]
    missing = [c for c in bcols if c not in ncols]
    extra = [c for c in ncols if c not in bcols]
    if missing:
        problems.append(f"columns missing in NEW: {missing}")
    if extra and not ignore_extra:
        problems.append(f"columns only in NEW: {extra}")
    common = [c for c in bcols if c in ncols]
    if base.height != new.height:
        problems.append(f"rows {base.height} vs {new.height}")
        return problems
    keys = [c for c in common if not _is_float(base.schema[c]) and not isinstance(
        base.schema[c], pl.List | pl.Struct | pl.Array) and base.schema[c] != pl.Binary]
    b = base.select(common)
    n = new.select(common)
    for c in common:  # compare values, not storage types (e.g. categorical vs string)
        if b.schema[c] != n.schema[c]:
            try:
                n = n.with_columns(pl.col(c).cast(b.schema[c]))
            except Exception:  # noqa: BLE001
                problems.append(f"{c}: dtype {b.schema[c]} vs {n.schema[c]}")
    # float columns break ties: a table written in several files (a Delta table, a streamed
    # can_signals) reads back in file order, so rows of one key are compared as a set
    floats = [c for c in common if _is_float(base.schema[c])]
    if keys or floats:
        b = b.sort(keys + floats, nulls_last=True, maintain_order=True)
        n = n.sort(keys + floats, nulls_last=True, maintain_order=True)
    for c in common:
        x, y = b[c], n[c]
        if _is_float(x.dtype):
            xa = x.to_numpy().astype(float)
            ya = y.to_numpy().astype(float)
            both_nan = np.isnan(xa) & np.isnan(ya)
            close = np.isclose(xa, ya, rtol=rtol, atol=1e-12) | both_nan
            if not close.all():
                i = int(np.argmax(~close))
                d = np.nanmax(np.abs(xa - ya)[~close]) if (~close).any() else 0.0
                problems.append(f"{c}: {int((~close).sum())} values differ (max |diff| {d:.3g}; "
                                f"first at row {i}: {xa[i]!r} vs {ya[i]!r})")
        else:
            eq = (x == y) | (x.is_null() & y.is_null())
            bad = (~eq.fill_null(False)).sum()
            if bad:
                i = int((~eq.fill_null(False)).arg_max())
                problems.append(f"{c}: {bad} values differ (first at row {i}: {x[i]!r} vs {y[i]!r})")
    return problems


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("base", type=Path)
    ap.add_argument("new", type=Path)
    ap.add_argument("--tables", help="comma-separated table names (default: every table of BASE)")
    ap.add_argument("--rtol", type=float, default=1e-9)
    ap.add_argument("--ignore-extra-columns", action="store_true")
    a = ap.parse_args(argv)
    names = sorted(a.tables.split(",")) if a.tables else sorted(tables_of(a.base))
    new_names = tables_of(a.new)
    failed = 0
    for t in names:
        bt = load(a.base, t)
        if bt is None:
            print(f"{t:18s} (not in BASE)")
            continue
        if t not in new_names:
            print(f"{t:18s} MISSING in NEW")
            failed += 1
            continue
        nt = load(a.new, t)
        if nt is None:
            print(f"{t:18s} unreadable in NEW")
            failed += 1
            continue
        probs = compare(bt, nt, a.rtol, a.ignore_extra_columns)
        if probs:
            failed += 1
            print(f"{t:18s} DIFFERS ({bt.height} rows): " + "; ".join(probs))
        else:
            print(f"{t:18s} equal ({bt.height} rows, {len(bt.columns)} columns)")
    only_new = sorted(new_names - set(names))
    if only_new:
        print(f"tables only in NEW: {only_new}")
    print("ALL EQUAL" if not failed else f"{failed} table(s) differ")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
