"""The one atomic-write helper (mobility.io) and the one Markdown table formatter (mobility.markdown)."""
from __future__ import annotations

import os

import polars as pl
import pytest

from mobility.io import atomic_path, atomic_write_parquet, atomic_write_text, temp_path
from mobility.markdown import markdown_table


def test_atomic_write_replaces_only_when_complete(tmp_path):
    p = tmp_path / "sub" / "t.parquet"
    df = pl.DataFrame({"a": [1, 2]})
    assert atomic_write_parquet(df, p) == p                     # parent folder created
    assert pl.read_parquet(p).equals(df)
    with pytest.raises(RuntimeError, match="disk full"):
        with atomic_path(p) as tmp:
            pl.DataFrame({"a": [3]}).write_parquet(tmp)
            raise RuntimeError("disk full")
    assert pl.read_parquet(p).equals(df)                        # old content kept
    assert os.listdir(p.parent) == ["t.parquet"]                # no temporary file left
    atomic_write_text(p.with_suffix(".md"), "# ä\n")
    assert p.with_suffix(".md").read_text(encoding="utf-8") == "# ä\n"


def test_temp_path_is_hidden_next_to_the_target_and_unique(tmp_path):
    a, b = temp_path(tmp_path / "x.parquet"), temp_path(tmp_path / "x.parquet")
    assert a.parent == tmp_path and a.name.startswith(".x.parquet.") and a.suffix == ".tmp"
    assert a != b


def test_markdown_table_plain_and_aligned():
    rows = [("eq1", 1.5, None), ("m|2", 20.25, "x")]
    fmt = lambda v: "" if v is None else str(v)  # noqa: E731
    assert markdown_table(["id", "km", "note"], rows, fmt) == (
        "| id | km | note |\n|---|---|---|\n| eq1 | 1.5 |  |\n| m\\|2 | 20.25 | x |")
    assert markdown_table(["id", "km"], [("a", 1), ("bbbb", 22)], align=True) == (
        "| id   | km |\n|------|----|\n| a    | 1  |\n| bbbb | 22 |")
