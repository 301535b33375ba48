"""The shared ``make_frames`` builder (tests/conftest.py) gives a table the physics can read."""
from __future__ import annotations

import polars as pl

from mobility.schemas import FRAMES_1HZ


def test_make_frames_conforms_to_frames_1hz(make_frames):
    f = make_frames([0.0, 1.0, 3.0, 3.0], gear=2)
    assert list(f.columns[: len(FRAMES_1HZ)]) == list(FRAMES_1HZ)
    assert f.schema["gear"] == pl.Int16
    # Eq. 11 central difference in the middle: (3 - 0)/2
    assert f["accel_mps2"][1] == 1.5
    assert f["engine_speed_rpm"].null_count() == 4
