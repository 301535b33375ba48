"""The demo's sample fleet round-trips through the Dagster assets: simulate -> ingest -> duty
cycles, with the expected missions, partitions and row counts (issue 8), and the validation
table shows the Trimble patrol beating the thesis' 20 % (Bozdech 2011, Sec. 4.4.3)."""
import dagster as dg
import numpy as np
import polars as pl
import pytest

from mobility.catalog import connect
from mobility.simulate import build_sample_fleet
from pipelines.ingest import ingest

pytestmark = pytest.mark.slow  # the demo fleet is simulated and ingested once (~1 min)


@pytest.fixture(scope="module")
def demo_base(tmp_path_factory):
    return tmp_path_factory.mktemp("demo")


@pytest.fixture(scope="module")
def demo(demo_base):
    base = demo_base
    keys = build_sample_fleet(base / "landing", seed=3, scale=0.2)
    with dg.instance_for_test() as instance:
        summary = ingest(base / "landing", base / "lake", progress=False, instance=instance)
        partitions = sorted(instance.get_dynamic_partitions("missions"))
    con = connect(str(base / "lake"))
    yield keys, summary, partitions, con
    con.close()


def q(con, sql):
    return con.sql(sql).pl()


def test_every_simulated_mission_is_a_partition_and_ingests(demo):
    keys, summary, partitions, con = demo
    expected = sorted(f"{v}.{m}" for v, m in keys)
    assert len(expected) == 15
    assert partitions == expected
    assert sorted(summary.done) == expected and not summary.failed
    m = q(con, "select vehicle_id || '.' || mission_id as k, status, site, gps_epochs, can_frames from missions")
    assert sorted(m["k"]) == expected and set(m["status"]) == {"ok"}
    assert set(m["site"].drop_nulls()) == {"knoxville", "fort-lewis", "pohakuloa"}


def test_row_counts_agree_between_tables(demo):
    _, _, _, con = demo
    counts = q(con, """
        select m.vehicle_id, m.mission_id, m.gps_epochs, m.can_frames,
               (select count(*) from gps_fixes g where g.vehicle_id = m.vehicle_id and g.mission_id = m.mission_id) as fixes,
               (select count(*) from frames_1hz f where f.vehicle_id = m.vehicle_id and f.mission_id = m.mission_id) as frames,
               (select count(*) from power_1hz p where p.vehicle_id = m.vehicle_id and p.mission_id = m.mission_id) as power,
               (select count(*) from mission_summary s where s.vehicle_id = m.vehicle_id and s.mission_id = m.mission_id) as summ
        from missions m""")
    assert (counts["gps_epochs"] == counts["fixes"]).all()
    assert (counts["frames"] == counts["power"]).all() and (counts["frames"] > 0).all()
    assert (counts["summ"] == 1).all()
    eq = counts.filter(pl.col("vehicle_id") == "equinox")
    assert (eq["can_frames"] > 1000).all()  # the Equinox carries CAN (candump, ASC, BLF)
    assert (counts.filter(pl.col("vehicle_id").str.starts_with("stryker"))["can_frames"] == 0).all()


def test_duty_cycles_and_exceedance_are_consistent(demo):
    _, _, _, con = demo
    shares = q(con, "select vehicle_id, mission_id, sum(share) as s from duty_cycle group by all")
    assert np.allclose(shares["s"].to_numpy(), 1.0)
    ex = q(con, "select vehicle_id, mission_id, p_kw, share_greater from exceedance order by 1, 2, 3")
    for _, g in ex.group_by(["vehicle_id", "mission_id"]):
        assert (np.diff(g["share_greater"].to_numpy()) <= 1e-12).all()
    fleet = q(con, "select vehicle_type, sum(share) as s from fleet_duty_cycle_by_vehicle_type group by 1")
    assert set(fleet["vehicle_type"]) >= {"suv", "military-8x8"}
    assert np.allclose(fleet["s"].to_numpy(), 1.0)


def test_offroad_installation_uses_its_cone_index_polygons(demo):
    _, _, _, con = demo
    ci = q(con, "select distinct ci_kpa from power_1hz where mission_id = 'pta-2009-11-09' and ci_kpa is not null")
    assert {1536.0, 1970.0} <= set(ci["ci_kpa"].round(1).to_list())


def test_validation_table_trimble_patrol_beats_the_thesis(demo):
    _, _, _, con = demo
    v = q(con, "select mission_id, ape_avg_positive, n from validation where segment = 'all'")
    assert set(v["mission_id"]) == {f"{t}-{r}" for t in ("d1-mr", "d1-grade", "d1-inertia", "d2-patrol")
                                    for r in ("trimble", "garmin")}
    trimble = v.filter(pl.col("mission_id") == "d2-patrol-trimble")
    assert trimble["n"][0] > 200
    assert trimble["ape_avg_positive"][0] < 0.20  # thesis, Trimble 132: 20 %


def _readme_blocks(lang: str, doc: str = "README.md") -> list[str]:
    import re
    from pathlib import Path

    text = (Path(__file__).resolve().parent.parent / doc).read_text(encoding="utf-8")
    return re.findall(rf"```{lang}\n(.*?)```", text, flags=re.S)


def test_readme_sql_examples_run_as_written_against_the_demo_output(demo, demo_base, capsys):
    """Every statement of the README's ``sql`` blocks runs through ``mobility sql`` on the demo's
    lake and returns rows (issue 13: the README's SQL path must work from a fresh venv)."""
    from pipelines.cli import _sql_statements
    from pipelines.cli import main as cli

    lake = demo_base / "lake"
    stmts = [s for block in _readme_blocks("sql") for s in _sql_statements(block)]
    assert len(stmts) >= 3
    for s in stmts:
        assert cli(["sql", "--lake", str(lake), "-c", s]) == 0, s
        out = capsys.readouterr().out
        assert "│" in out, (s, out)
        assert demo[3].sql(s).fetchall(), s


def test_schema_doc_sql_examples_return_rows_on_the_demo_output(demo):
    """Every example query of docs/SCHEMA.md names tables, columns and missions the demo has: each
    returns rows on the demo's catalog."""
    from pipelines.cli import _sql_statements

    stmts = [s for block in _readme_blocks("sql", "docs/SCHEMA.md") for s in _sql_statements(block)]
    assert len(stmts) >= 4
    for s in stmts:
        assert demo[3].sql(s).fetchall(), s


def test_readme_python_example_runs_on_a_demo_mission(demo, demo_base):
    """The README's ``python`` block runs as written, with the demo folder where it says."""
    lake = demo_base / "lake"
    (block,) = _readme_blocks("python")
    code = block.replace('"mobility-demo/landing/', f'"{lake.parent}/landing/')
    assert code != block, "the README's example no longer names a demo mission path"
    ns: dict = {}
    exec(compile(code, "README.md", "exec"), ns)  # noqa: S102
    out = ns["out"]
    assert out["power_1hz"].height > 100 and out["mission_summary"].height == 1

