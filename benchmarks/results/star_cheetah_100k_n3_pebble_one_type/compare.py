"""Say whether a rerun repeats a stored run: ``eval.json`` equal, and ``metrics.jsonl`` equal
line by line less the wall-clock ``time`` fields. Prints only where they first differ, no figures.

    PYTHONPATH=. python benchmarks/results/star_cheetah_100k_n3_pebble_one_type/compare.py \\
        STORED_RUN_DIR RERUN_DIR
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from benchmarks.bench_rerun_match import compare_events, load_events


def compare(stored: Path, rerun: Path) -> str:
    a, b = load_events(stored / "metrics.jsonl"), load_events(rerun / "metrics.jsonl")
    n = min(len(a), len(b))
    match = compare_events(b[:n], a[:n])
    if not match["repeats"]:
        where = match["departs"]
        keys = sorted(where["figures"])
        return (
            f"departs at metrics line {where['index'] + 1} (event {where['event']!r}, keys {keys})"
        )
    if len(a) != len(b):
        return f"metrics lengths differ: {len(a)} stored lines, {len(b)} rerun lines"
    same_eval = json.loads((stored / "eval.json").read_text()) == json.loads(
        (rerun / "eval.json").read_text()
    )
    if not same_eval:
        return f"all {len(a)} metrics lines repeat but eval.json differs"
    return f"identical: all {len(a)} metrics lines (less 'time') and eval.json"


if __name__ == "__main__":
    stored, rerun = Path(sys.argv[1]), Path(sys.argv[2])
    print(f"{rerun.name}: {compare(stored, rerun)}")
