"""The Parquet lake (CONTRACT.md §4): ``<root>/<table>/vehicle_id=<v>/mission_id=<m>/data.parquet``.

One file per (table, mission). Writing a mission again *replaces* its file, so re-materialising a
mission never duplicates rows; an empty frame is written too (with its schema), so a re-run that
yields no rows clears the old ones. Writes are atomic: the frame goes to a temporary file in the
same folder (a name the catalog's ``*/*/data.parquet`` glob does not match), which is then renamed
onto ``data.parquet`` (``os.replace``; readers see the old file or the new one, never half a file).
Adding a mission touches only that mission's folders: the cost does not depend on the fleet size.

``root`` is a local folder or an fsspec URL (``s3://bucket/lake``, ``memory://lake``...). For a
remote root the temporary object is written, then moved onto ``data.parquet`` (object stores have
no atomic rename; the move is a copy + delete, so a reader may briefly see the old object).
"""
from __future__ import annotations

import os
import re
import uuid
from pathlib import Path

import polars as pl

from mobility.config import check_id
from mobility.io import atomic_write_parquet

DATA_FILE = "data.parquet"
TABLE_RE = re.compile(r"^[a-z][a-z0-9_]{0,63}$")
ID_COLUMNS = ("vehicle_id", "mission_id")


def _is_remote(root: str) -> bool:
    return "://" in root and not root.startswith("file://")


def check_table(table: str) -> str:
    """Table names are lower-case identifiers (``[a-z][a-z0-9_]*``): no path tricks."""
    if not isinstance(table, str) or not TABLE_RE.match(table):
        from mobility.errors import InputError

        raise InputError(None, f"invalid table name {table!r}: must match [a-z][a-z0-9_]{{0,63}}")
    return table


class Lake:
    """A hive-layout Parquet lake rooted at a local folder or an fsspec URL."""

    def __init__(self, root: str | os.PathLike):
        root = str(root)
        self.remote = _is_remote(root)
        if self.remote:
            import fsspec

            self.fs, _ = fsspec.core.url_to_fs(root)
            self.root = root.rstrip("/")
        else:
            if root.startswith("file://"):
                root = root[len("file://"):]
            self.fs = None
            self.root = str(Path(root).expanduser().resolve())

    def __repr__(self) -> str:
        return f"Lake({self.root!r})"

    # -- paths -------------------------------------------------------------------------------
    def mission_dir(self, table: str, vehicle_id: str, mission_id: str) -> str:
        check_table(table)
        check_id(vehicle_id, "vehicle_id")
        check_id(mission_id, "mission_id")
        return f"{self.root}/{table}/vehicle_id={vehicle_id}/mission_id={mission_id}"

    def path(self, table: str, vehicle_id: str, mission_id: str) -> str:
        """``<root>/<table>/vehicle_id=<v>/mission_id=<m>/data.parquet`` (ids validated)."""
        return f"{self.mission_dir(table, vehicle_id, mission_id)}/{DATA_FILE}"

    def glob(self, table: str) -> str:
        """The glob over every mission file of ``table`` (what the catalog's views read)."""
        return f"{self.root}/{check_table(table)}/*/*/{DATA_FILE}"

    # -- write / read ------------------------------------------------------------------------
    def write(self, table: str, vehicle_id: str, mission_id: str, df: pl.DataFrame) -> str:
        """Write one mission's rows of ``table``, replacing any earlier file; returns the path.

        ``vehicle_id`` and ``mission_id`` (String) are put first; columns of those names already in
        ``df`` are replaced. Empty frames are written with their schema.
        """
        final = self.path(table, vehicle_id, mission_id)
        out = df.drop([c for c in ID_COLUMNS if c in df.columns]).select(
            pl.lit(vehicle_id, dtype=pl.String).alias("vehicle_id"),
            pl.lit(mission_id, dtype=pl.String).alias("mission_id"),
            pl.all(),
        ) if df.width else pl.DataFrame(
            {"vehicle_id": [vehicle_id] * df.height, "mission_id": [mission_id] * df.height},
            schema={"vehicle_id": pl.String, "mission_id": pl.String},
        )
        folder = final.rsplit("/", 1)[0]
        tmp = f"{folder}/.{DATA_FILE}.{os.getpid()}.{uuid.uuid4().hex}.tmp"
        if self.remote:
            self.fs.makedirs(folder, exist_ok=True)
            with self.fs.open(tmp, "wb") as f:
                out.write_parquet(f, statistics=True)
            self.fs.mv(tmp, final)
            return final
        os.makedirs(folder, exist_ok=True)
        atomic_write_parquet(out, final, statistics=True)
        return final

    def write_chunks(self, table: str, vehicle_id: str, mission_id: str, chunks, schema: dict) -> str:
        """Like `write`, for a table too long to hold: ``chunks`` is an iterable of frames with the
        columns ``schema``, consumed once and written as they come (one file, atomically, at most a
        chunk in memory; a local lake only - a remote one collects the chunks and writes them)."""
        final = self.path(table, vehicle_id, mission_id)
        ids = [pl.lit(vehicle_id, dtype=pl.String).alias("vehicle_id"),
               pl.lit(mission_id, dtype=pl.String).alias("mission_id")]
        tagged = (c.drop([k for k in ID_COLUMNS if k in c.columns]).select(*ids, pl.all()) for c in chunks)
        if self.remote:
            parts = list(tagged)
            return self.write(table, vehicle_id, mission_id, pl.concat(parts) if parts else pl.DataFrame(schema=schema))
        from mobility.io import write_parquet_chunks

        os.makedirs(final.rsplit("/", 1)[0], exist_ok=True)
        write_parquet_chunks(tagged, final, {"vehicle_id": pl.String, "mission_id": pl.String, **schema})
        return final

    def exists(self, table: str, vehicle_id: str, mission_id: str) -> bool:
        p = self.path(table, vehicle_id, mission_id)
        return self.fs.exists(p) if self.remote else os.path.isfile(p)

    def read(self, table: str, vehicle_id: str, mission_id: str) -> pl.DataFrame:
        """One mission's rows of ``table`` (raises FileNotFoundError if it was never written)."""
        p = self.path(table, vehicle_id, mission_id)
        if self.remote:
            if not self.fs.exists(p):
                raise FileNotFoundError(p)
            with self.fs.open(p, "rb") as f:
                return pl.read_parquet(f)
        if not os.path.isfile(p):
            raise FileNotFoundError(p)
        return pl.read_parquet(p)

    def read_table(self, table: str) -> pl.DataFrame:
        """Every mission's rows of ``table`` (union by column name); empty frame if none."""
        files = self.files(table)
        if not files:
            return pl.DataFrame()
        if self.remote:
            frames = []
            for p in files:
                with self.fs.open(p, "rb") as f:
                    frames.append(pl.read_parquet(f))
            return pl.concat(frames, how="diagonal_relaxed")
        return pl.concat([pl.read_parquet(p) for p in files], how="diagonal_relaxed")

    # -- listing / deleting --------------------------------------------------------------------
    def _listdir(self, path: str) -> list[str]:
        if self.remote:
            if not self.fs.exists(path):
                return []
            return sorted(p.rstrip("/").rsplit("/", 1)[-1] for p in self.fs.ls(path, detail=False))
        try:
            return sorted(e.name for e in os.scandir(path) if e.is_dir())
        except FileNotFoundError:
            return []

    def tables(self) -> list[str]:
        """Tables with a folder in the lake (hidden entries and the catalog file excluded)."""
        return [t for t in self._listdir(self.root) if TABLE_RE.match(t) and self._is_dir(f"{self.root}/{t}")]

    def _is_dir(self, path: str) -> bool:
        return self.fs.isdir(path) if self.remote else os.path.isdir(path)

    def missions(self, table: str) -> list[tuple[str, str]]:
        """(vehicle_id, mission_id) of every mission file of ``table``."""
        out = []
        base = f"{self.root}/{check_table(table)}"
        for vdir in self._listdir(base):
            if not vdir.startswith("vehicle_id="):
                continue
            for mdir in self._listdir(f"{base}/{vdir}"):
                if mdir.startswith("mission_id="):
                    v, m = vdir.split("=", 1)[1], mdir.split("=", 1)[1]
                    if self._exists(f"{base}/{vdir}/{mdir}/{DATA_FILE}"):
                        out.append((v, m))
        return out

    def _exists(self, p: str) -> bool:
        return self.fs.exists(p) if self.remote else os.path.isfile(p)

    def has_files(self, table: str) -> bool:
        """Whether ``table`` has at least one mission file (stops at the first one found)."""
        base = f"{self.root}/{check_table(table)}"
        if self.remote:
            return bool(self.fs.glob(f"{base}/*/*/{DATA_FILE}"))
        try:
            with os.scandir(base) as vdirs:
                for v in vdirs:
                    if not (v.is_dir() and v.name.startswith("vehicle_id=")):
                        continue
                    with os.scandir(v.path) as mdirs:
                        for m in mdirs:
                            if m.name.startswith("mission_id=") and os.path.isfile(f"{m.path}/{DATA_FILE}"):
                                return True
        except FileNotFoundError:
            return False
        return False

    def files(self, table: str) -> list[str]:
        return [self.path(table, v, m) for v, m in self.missions(table)]

    def delete_mission(self, vehicle_id: str, mission_id: str) -> list[str]:
        """Remove the mission's file from every table; returns the paths removed."""
        removed = []
        for t in self.tables():
            d = self.mission_dir(t, vehicle_id, mission_id)
            p = f"{d}/{DATA_FILE}"
            if self.remote:
                if self.fs.exists(d):
                    if self.fs.exists(p):
                        removed.append(p)
                    self.fs.rm(d, recursive=True)
                continue
            if os.path.isfile(p):
                os.remove(p)
                removed.append(p)
            if os.path.isdir(d):
                for leftover in os.listdir(d):  # stray temp files of an interrupted write
                    os.remove(os.path.join(d, leftover))
                os.rmdir(d)
                vdir = os.path.dirname(d)
                if not os.listdir(vdir):
                    os.rmdir(vdir)
        return removed
