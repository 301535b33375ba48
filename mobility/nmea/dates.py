"""Dates of a file's epochs, chunk by chunk (see "Dates and time" in the package docstring): the date
anchors (RMC-A/ZDA, else RMC-V, else the ``date`` argument), UTC midnight steps, GPS week rollover,
and the epochs held back (spilled to disk past a limit) until the file's anchor is known."""
from __future__ import annotations

import datetime as dt
from collections.abc import Iterator
from pathlib import Path

import polars as pl

from mobility.errors import InputError

ROLLOVER_BEFORE = dt.date(2000, 1, 1)
"""Anchor dates before this day are taken as GPS-week-rollover dates and moved by +1024 weeks."""
ROLLOVER_DAYS = 1024 * 7
_DAY_US = 86_400_000_000
_HALF_DAY_US = _DAY_US // 2


def _roll(d: dt.date) -> dt.date:
    return d + dt.timedelta(days=ROLLOVER_DAYS) if d < ROLLOVER_BEFORE else d


class Dates:
    """Dates of one file's epochs, chunk by chunk (see "Dates and time" in the module docstring).

    The anchor column is chosen for the whole file (RMC-A/ZDA dates if the file has any, else RMC-V
    dates, else the ``date`` argument), so epochs before the first RMC-A/ZDA date are held back
    until one appears (or the file ends). Past ``spill_at`` held-back epochs they are written to a
    temporary Arrow IPC file (``spill``) and read back one piece at a time when their dates are known."""

    def __init__(self, src: str, date: dt.date | None, spill: bool, spill_at: int):
        self.src, self.date, self.spill, self.spill_at = src, date, spill, spill_at
        self.prev_tod = None            # time of day of the previous epoch (for midnight steps)
        self.cum = 0                    # days stepped so far
        self.k = 0                      # epochs so far (index in the file)
        self.col: str | None = None     # anchor column once chosen ("date_a", "date_v", "")
        self.base: dt.date | None = None  # date - cum of the last anchor (forward fill)
        self.base_v: dt.date | None = None
        self.n_roll = {"date_a": 0, "date_v": 0, "": 0}
        self.prev_utc = None
        self.back_n, self.back_line = 0, None
        self.held: list = []            # frames / spilled file paths, in file order
        self.n_held = 0
        self.tmpdir: str | None = None

    def _prep(self, ep: pl.DataFrame) -> pl.DataFrame:
        d = pl.col("tod_us") - pl.col("tod_us").shift(1, fill_value=self.prev_tod)
        ep = ep.with_columns(
            k=pl.int_range(pl.len(), dtype=pl.Int64) + self.k,
            cum=pl.when(d < -_HALF_DAY_US).then(1).when(d > _HALF_DAY_US).then(-1).otherwise(0)
            .fill_null(0).cast(pl.Int64).cum_sum() + self.cum)
        self.prev_tod = ep["tod_us"][-1]
        self.cum = int(ep["cum"][-1])
        self.k += ep.height
        for c in ("date_a", "date_v"):
            self.n_roll[c] += int((ep[c] < ROLLOVER_BEFORE).sum() or 0)
        return ep

    def _resolve(self, ep: pl.DataFrame) -> pl.DataFrame:
        if self.col:
            anchor = pl.col(self.col)
            anchor = pl.when(anchor < ROLLOVER_BEFORE).then(anchor + pl.duration(days=ROLLOVER_DAYS)) \
                .otherwise(anchor)
            base = (anchor - pl.duration(days=pl.col("cum"))).forward_fill() \
                .fill_null(pl.lit(self.base, pl.Date))
        else:
            base = pl.lit(self.base, pl.Date)
        ep = ep.with_columns(date=base + pl.duration(days=pl.col("cum")))
        self.base = (ep["date"][-1] - dt.timedelta(days=int(ep["cum"][-1]))) if ep.height else self.base
        ep = ep.with_columns(utc=(pl.col("date").cast(pl.Datetime("us"))
                                  + pl.duration(microseconds=pl.col("tod_us"))))
        utc = ep["utc"]
        back = (utc < utc.shift(1, fill_value=self.prev_utc)).fill_null(False)
        nb = int(back.sum())
        if nb:
            if self.back_line is None:
                self.back_line = int(ep["line_no"].filter(back)[0])
            self.back_n += nb
        self.prev_utc = utc[-1]
        return ep

    def _release(self) -> Iterator[pl.DataFrame]:
        held, self.held, self.n_held = self.held, [], 0
        for item in held:
            if isinstance(item, str):
                piece = pl.read_ipc(item)     # the spill directory is removed by close()
            else:
                piece = item
            yield self._resolve(piece)

    def push(self, ep: pl.DataFrame) -> Iterator[pl.DataFrame]:
        """Epoch frames of the next sentences, in file order -> resolved frames (maybe none yet)."""
        ep = self._prep(ep)
        if self.col is None:
            ia = ep["date_a"].is_not_null().arg_true()
            if not len(ia):
                if self.base_v is None:
                    iv = ep["date_v"].is_not_null().arg_true()
                    if len(iv):
                        i = int(iv[0])
                        self.base_v = _roll(ep["date_v"][i]) - dt.timedelta(days=int(ep["cum"][i]))
                self._hold(ep)
                return
            i = int(ia[0])
            self.col = "date_a"
            self.base = _roll(ep["date_a"][i]) - dt.timedelta(days=int(ep["cum"][i]))
            yield from self._release()
        yield self._resolve(ep)

    def _hold(self, ep: pl.DataFrame) -> None:
        self.held.append(ep)
        self.n_held += ep.height
        if self.spill and self.n_held > self.spill_at:
            import tempfile
            if self.tmpdir is None:
                self.tmpdir = tempfile.mkdtemp(prefix="nmea_spill_")
            frames = [f for f in self.held if not isinstance(f, str)]
            path = str(Path(self.tmpdir) / f"{len(self.held)}_{self.k}.arrow")
            pl.concat(frames).write_ipc(path)
            self.held = [f for f in self.held if isinstance(f, str)] + [path]
            self.n_held = 0

    def finish(self, warnings: list[str]) -> Iterator[pl.DataFrame]:
        """At the end of the file: choose the anchor if still open; resolve what is held back; add
        the date warnings."""
        if self.col is None:
            if self.base_v is not None:
                self.col, self.base = "date_v", self.base_v
                warnings.append(f"{self.src}: no date from a valid fix (RMC status A / ZDA); "
                                "using RMC dates of status V")
            elif self.date is not None:
                self.col, self.base = "", _roll(self.date)
                self.n_roll[""] = int(self.date < ROLLOVER_BEFORE)
            else:
                raise InputError(self.src, "no date in the log (GGA-only, no RMC/ZDA date): give "
                                 "mission.toml `date` or --date YYYY-MM-DD")
        n_roll = self.n_roll[self.col]
        if n_roll:
            warnings.append(f"{self.src}: {n_roll} epochs dated before {ROLLOVER_BEFORE} (GPS week "
                            "rollover): moved forward by 1024 weeks")
        yield from self._release()

    def close(self) -> None:
        if self.tmpdir is not None:
            import shutil
            shutil.rmtree(self.tmpdir, ignore_errors=True)
            self.tmpdir = None
