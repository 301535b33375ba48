"""Compare the side tables a lake had before they were folded (issue 11) with what the new tables hold.

    python scripts/compare_folded.py BASE_LAKE NEW_LAKE

BASE is a lake with the old tables ``can_inputs`` (model inputs only), ``can_gnss`` and
``mission_info``; NEW has ``can_inputs`` (model inputs plus the clock input ``gnss_utc_s``) and
``alignment``. Each old table is rebuilt from the new ones and compared value by value
(``scripts/compare_lakes.py``'s rules):

- can_inputs = new can_inputs without the clock input;
- can_gnss = the ``gnss_utc_s`` rows of new can_inputs (value = gnss_utc_s);
- mission_info = the columns of alignment of the same name; its ``info_json`` lists (receivers
  kept and dropped, moving thresholds, clock details, warnings) = alignment's list and JSON
  columns.

Prints one line per table and exits 1 if any differs. Use it with compare_lakes.py for the other
tables.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import polars as pl

sys.path.insert(0, str(Path(__file__).parent))
from compare_lakes import compare, load  # noqa: E402

CLOCK = ("gnss_utc_s",)
IDS = ["vehicle_id", "mission_id"]


def _current(df: pl.DataFrame) -> pl.DataFrame:
    return df.drop([c for c in ("_version",) if c in df.columns])


def rebuilt(new: Path) -> dict[str, pl.DataFrame]:
    ci = _current(load(new, "can_inputs"))
    al = _current(load(new, "alignment"))
    return {
        "can_inputs": ci.filter(~pl.col("input").is_in(list(CLOCK))),
        "can_gnss": ci.filter(pl.col("input") == "gnss_utc_s").select(*IDS, "t_log_s", gnss_utc_s="value"),
        "mission_info": al,
    }


def main(argv=None) -> int:
    args = argv if argv is not None else sys.argv[1:]
    if len(args) != 2:
        print(__doc__.splitlines()[2].strip(), file=sys.stderr)
        return 2
    base, new = Path(args[0]), Path(args[1])
    got = rebuilt(new)
    failed = 0
    for t, n in got.items():
        b = load(base, t)
        if b is None:
            print(f"{t:14s} (not in BASE)")
            continue
        b = _current(b)
        if t == "mission_info":
            info = [json.loads(x) for x in b["info_json"]]
            b = b.drop("info_json")
            # the lists of info_json against alignment's columns
            order = n.sort(IDS)
            bi = dict(zip(zip(b["vehicle_id"], b["mission_id"]), info))
            for r in order.iter_rows(named=True):
                old = bi.get((r["vehicle_id"], r["mission_id"]))
                if old is None:
                    continue
                pairs = {"receiver_source_files": r["receiver_source_files"],
                         "receivers_dropped": r["receivers_dropped"], "warnings": r.get("warnings") or [],
                         "moving_thresholds_mps": [r["moving_on_mps"], r["moving_off_mps"]],
                         "clock_details": json.loads(r["clock_details"]) if r["clock_details"] else {}}
                for k, v in pairs.items():
                    if k in old and old[k] != v:
                        print(f"{t:14s} DIFFERS: {r['vehicle_id']}/{r['mission_id']} {k}: {old[k]!r} vs {v!r}")
                        failed += 1
            n = n.select([c for c in n.columns if c in b.columns])
        problems = compare(b, n, 1e-9, ignore_extra=True)
        if problems:
            failed += 1
            print(f"{t:14s} DIFFERS: " + "; ".join(problems))
        else:
            print(f"{t:14s} equal ({b.height} rows, {b.width} columns)")
    print("ALL EQUAL" if not failed else f"{failed} difference(s)")
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
