"""What a Rerun recording costs a training run: ``pbrl-gym train`` with and without it.

Runs ``pbrl-gym train --algo star`` on HalfCheetah-v5 twice per round, with the recording
(``train.rrd``: the scalars, the learned and true reward traces of the evaluation episodes,
the first evaluation episode of every evaluation as video frames, the queried segment pairs
of every feedback round) and with ``--no-rerun``, alternating, ``--rounds`` times in one
process; each round's ratio is taken within the round and the median reported, with the size
of the recording. Writes ``docs/results/rerun_cost.json``.

Usage: python benchmarks/bench_rerun_cost.py [--steps 6000] [--rounds 2]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from dataclasses import replace

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

from agents.train import TrainSpec, train  # noqa: E402


def timed(spec: TrainSpec) -> tuple[float, int]:
    """Wall seconds of one run and the bytes of its ``.rrd`` files."""
    t0 = time.perf_counter()
    train(spec)
    wall = time.perf_counter() - t0
    size = sum(os.path.getsize(os.path.join(spec.out, f)) for f in os.listdir(spec.out)
               if f.endswith(".rrd"))  # fmt: skip
    return wall, size


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--env", default="HalfCheetah-v5")
    parser.add_argument("--steps", type=int, default=6000)
    parser.add_argument("--feedback", type=int, default=40)
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--out", default="docs/results/rerun_cost.json")
    args = parser.parse_args()
    root = tempfile.mkdtemp(prefix="bench-rerun-")
    base = TrainSpec(env=args.env, algo="star", steps=args.steps, seed=0, progress=False,
                     preference={"max_feedback": args.feedback}, eval_episodes=1,
                     out=os.path.join(root, "x"))  # fmt: skip
    walls: dict[str, list[float]] = {"rerun": [], "no-rerun": []}
    rrd_bytes = 0
    for r in range(args.rounds):
        for name in walls:
            spec = replace(base, rerun=name == "rerun", out=os.path.join(root, f"{name}-{r}"))
            wall, size = timed(spec)
            walls[name].append(wall)
            rrd_bytes = max(rrd_bytes, size)
            print(f"round {r}: {name:9s} {wall:7.1f} s", flush=True)
    ratios = np.array(walls["rerun"]) / np.array(walls["no-rerun"])
    fig = {
        "env": args.env, "algo": "star", "steps": args.steps, "feedback": args.feedback,
        "rounds": args.rounds, "seconds": walls, "rrd_bytes": rrd_bytes,
        "overhead_pct_median": float(100 * (np.median(ratios) - 1)),
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        "machine": f"{platform.machine()}, {os.cpu_count()} CPUs, load {os.getloadavg()[0]:.1f}",
    }  # fmt: skip
    print(
        f"recording costs {fig['overhead_pct_median']:+.1f}% of the run's wall time "
        f"(median of {args.rounds} rounds); train.rrd: {rrd_bytes / 2**20:.1f} MiB"
    )
    os.makedirs(os.path.dirname(args.out) or ".", exist_ok=True)
    with open(args.out, "w", encoding="utf-8") as f:
        json.dump(fig, f, indent=2)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
