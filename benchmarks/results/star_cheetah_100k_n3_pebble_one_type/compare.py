"""Say whether a rerun repeats a stored run: ``eval.json`` equal, and ``metrics.jsonl`` equal
line by line less the wall-clock ``time`` fields. Prints only where they first differ, no figures.

    python compare.py STORED_RUN_DIR RERUN_DIR
"""

from __future__ import annotations

import json
import sys
from pathlib import Path


def _rows(run: Path) -> list[dict]:
    rows = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines() if line]
    return [{k: v for k, v in r.items() if k != "time"} for r in rows]


def compare(stored: Path, rerun: Path) -> str:
    a, b = _rows(stored), _rows(rerun)
    for i, (x, y) in enumerate(zip(a, b, strict=False)):
        if x != y:
            keys = sorted(k for k in x.keys() | y.keys() if x.get(k) != y.get(k))
            return f"departs at metrics line {i + 1} (event {x.get('event')!r}, keys {keys})"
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
