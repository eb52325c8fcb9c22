"""Does `pbrl-gym train` learn Pendulum-v1 from preferences at its defaults in 8000 steps?

The settings of the slow learning test (`tests/agents/test_star_learning.py`): every default of
`pbrl-gym train` (100 scripted labels, the feedback schedule scaled to 8000 steps, 2x256
networks), a 10-episode final evaluation on the true reward, over several seeds, so that the
test's threshold and seeds rest on more than one run.

Usage:
    python benchmarks/bench_pendulum_defaults.py --algos pebble star-sac --seeds 0 1 2 3 4 \
        --out docs/results/pendulum_defaults.csv

Run folders go to ``--runs`` (default ``benchmarks/results/pendulum_defaults``, not in git); a
run whose ``eval.json`` is there already is read, not trained again. Prints and writes one row
per run: algorithm, seed, final true return (10-episode mean), labels spent, the run's own
seconds.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

from agents.spec import TrainSpec  # noqa: E402
from agents.train import train  # noqa: E402

FIELDS = ["algo", "seed", "steps", "return_true", "labels", "seconds"]


def run_one(algo: str, seed: int, steps: int, runs: Path) -> dict:
    """Train (or read) one run and return its row."""
    out = runs / f"{algo}-s{seed}"
    done = out / "eval.json"
    if not done.exists():
        spec = TrainSpec(
            env="Pendulum-v1", algo=algo, steps=steps, seed=seed, out=str(out),
            eval_episodes=10, rerun=False, progress=False,
        )  # fmt: skip
        train(spec, overwrite=True)
    result = json.loads(done.read_text())
    *_, last = (out / "metrics.jsonl").read_text().splitlines()
    return {
        "algo": algo, "seed": seed, "steps": int(result["steps"]),
        "return_true": round(result["eval/return_true"], 1), "labels": int(result["labels"]),
        "seconds": round(json.loads(last)["time"]),
    }  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--algos", nargs="+", default=["pebble", "star-sac"])
    p.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2, 3, 4])
    p.add_argument("--steps", type=int, default=8000)
    p.add_argument("--runs", type=Path, default=Path("benchmarks/results/pendulum_defaults"))
    p.add_argument("--out", type=Path, default=Path("docs/results/pendulum_defaults.csv"))
    args = p.parse_args(argv)
    rows = []
    for algo in args.algos:
        for seed in args.seeds:
            rows.append(run_one(algo, seed, args.steps, args.runs))
            print(json.dumps(rows[-1]), flush=True)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    with args.out.open("w", newline="", encoding="utf-8") as f:
        writer = csv.DictWriter(f, FIELDS)
        writer.writeheader()
        writer.writerows(rows)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
