"""``Lake.write_read`` (what the IO manager hands to downstream steps of the same run instead of
reading the table back) must be exactly what ``Lake.read`` of that version returns from Delta:
same columns, order, dtypes and values, on a new table, on a table other missions made wider (more
columns, other types), with unsigned / categorical / null / datetime / list columns; and the
streamed ``write_chunks`` (dictionary-encoded text on the way to Delta) reads back as written."""
import datetime as dt

import polars as pl
import pytest
from polars.testing import assert_frame_equal

from mobility.lake import Lake

V1 = "20261215T000000Z-aaaa"
V2 = "20261215T000001Z-bbbb"


def _frame(n: int = 5) -> pl.DataFrame:
    t0 = dt.datetime(2026, 12, 15, 8, 0, 0)
    return pl.DataFrame({
        "utc": [t0 + dt.timedelta(seconds=i) for i in range(n)],
        "speed_mps": [float(i) * 1.5 for i in range(n)],
        "gear": pl.Series([1, 2, None, 4, 5][:n], dtype=pl.UInt8),
        "frame_id": pl.Series(range(n), dtype=pl.UInt32),
        "signal": pl.Series(["a", "b", "a", None, "c"][:n], dtype=pl.Categorical),
        "nothing": pl.Series([None] * n, dtype=pl.Null),
        "warnings": [["x"], [], None, ["y", "z"], ["x"]][:n],
        "f32": pl.Series([0.5] * n, dtype=pl.Float32),
    })


@pytest.mark.parametrize("table", ["gps_fixes", "can_signals", "scratch"])
def test_write_read_is_what_read_returns(tmp_path, table):
    lk = Lake(str(tmp_path / "lake"))
    df = _frame()
    _, rows = lk.write_read(table, "veh", "m1", df, version=V1)
    assert_frame_equal(rows, lk.read(table, "veh", "m1", version=V1))
    # a table another mission made wider: an extra column, wider types of the shared ones
    other = df.with_columns(pl.col("f32").cast(pl.Float64), pl.col("gear").cast(pl.Int64),
                            extra=pl.lit("e")).drop("nothing")
    lk.write(table, "veh", "m0", other)
    _, rows = lk.write_read(table, "veh", "m2", df, version=V2)
    back = lk.read(table, "veh", "m2", version=V2)
    assert_frame_equal(rows, back)
    assert "extra" not in back.columns  # the columns this version wrote, not the union
    # published (no version): the same
    _, rows = lk.write_read(table, "veh", "m3", df.head(0))
    assert_frame_equal(rows, lk.read(table, "veh", "m3"))


def test_write_chunks_reads_back_as_written(tmp_path):
    lk = Lake(str(tmp_path / "lake"))
    df = _frame().drop("nothing", "warnings")
    lk.write("can_signals", "veh", "seed", df.with_columns(pl.col("signal").cast(pl.String)))
    chunks = [df.head(2), df.slice(2, 3)]
    lk.write_chunks("can_signals", "veh", "m1", iter(chunks), dict(df.schema), version=V1)
    got = lk.read("can_signals", "veh", "m1", version=V1).sort("utc")  # chunks may land in several files
    want = lk.write_read("can_signals", "veh", "m2", df, version=V2)[1]
    assert_frame_equal(got.drop("mission_id"), want.drop("mission_id"))
    assert got["signal"].cast(pl.String).to_list() == ["a", "b", "a", None, "c"]
    assert got["vehicle_id"].unique().to_list() == ["veh"] and got["mission_id"].unique().to_list() == ["m1"]
