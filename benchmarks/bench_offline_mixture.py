"""Offline STAR, MR, IQL, TD3+BC and BC on a Pendulum dataset where the reward decides.

Protocol: ``benchmarks/protocols/offline_table2_mixture.md``. The dataset,
``pbrl/pendulum/swing-up-or-random-v0`` (:func:`pendulum_datasets.make_dataset`: 10 swing-up
episodes with action noise 0.3 and 10 uniformly random ones), is written to a temporary
``MINARI_DATASETS_PATH`` unless that variable is set. Every method of :data:`METHODS` (with
each label budget of ``--labels`` for those that learn a reward) and seed of ``--seeds`` runs
with ``bench_offline.run_settings("Pendulum-v1", ...)`` in ``--workers`` processes; the table
(mean +- std of the normalised score over seeds) is printed and written with every run to
``--out`` (``docs/results/offline_mixture.csv`` and ``offline_mixture_runs.csv``).

Usage: python benchmarks/bench_offline_mixture.py [--seeds 100 101 102] [--workers 1]
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import os
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path

import numpy as np

DATASET = "pbrl/pendulum/swing-up-or-random-v0"
METHODS = {
    "bc": ("bc", None), "iql": ("iql", None), "td3bc": ("td3bc", None), "mr": ("mr", None),
    "star": ("star", None), "star-margin0": ("star", 0.0), "mr-shuffled": ("mr", None),
}  # fmt: skip
"""Method -> (``train_offline`` algorithm, margin override or None)."""
LABELLED = ("mr", "star", "star-margin0", "mr-shuffled")
OUT = Path(__file__).resolve().parents[1] / "docs" / "results" / "offline_mixture"
FIELDS = ("method", "labels", "seed", "normalized_score", "return_true", "reward_accuracy",
          "episode_return_corr", "cpu_s")  # fmt: skip


def run_one(job: tuple[str, int, int, int]) -> dict:
    """One run in a worker process: ``(method, labels, seed, steps)``."""
    import torch

    torch.set_num_threads(1)
    from bench_offline import run_settings, spoiled_rewards

    from agents.offline import load_minari, train_offline

    method, labels, seed, steps = job
    algo, margin = METHODS[method]
    kwargs = run_settings("Pendulum-v1", steps, seed)
    if margin is not None:
        kwargs["reward_config"] = replace(kwargs["reward_config"], margin=margin)
    shuffle = np.random.default_rng(seed).permutation
    t0 = time.process_time()
    with spoiled_rewards(shuffle) if method == "mr-shuffled" else contextlib.nullcontext():
        out = train_offline(load_minari(DATASET), algo=algo, feedback=labels, **kwargs)
    return {
        "method": method, "labels": labels, "seed": seed,
        "normalized_score": out["eval/normalized_score"], "return_true": out["eval/return_true"],
        "reward_accuracy": out.get("reward/accuracy", ""),
        "episode_return_corr": out.get("reward/episode_return_corr", ""),
        "cpu_s": time.process_time() - t0,
    }  # fmt: skip


def summary_table(rows: list[dict]) -> list[list[str]]:
    """One line per method and label budget: mean +- std (n) of the normalised score."""
    out = [["method", "labels", "normalised score (mean ± std over seeds)", "per seed"]]
    keys = dict.fromkeys((r["method"], r["labels"]) for r in rows)
    for method, labels in keys:
        runs = sorted((r for r in rows if (r["method"], r["labels"]) == (method, labels)),
                      key=lambda r: r["seed"])  # fmt: skip
        s = [r["normalized_score"] for r in runs]
        per_seed = ", ".join(f"{r['seed']}: {r['normalized_score']:.1f}" for r in runs)
        line = f"{np.mean(s):.1f} ± {np.std(s):.1f} (n={len(s)})"
        out.append([method, str(labels or "-"), line, per_seed])
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seeds", type=int, nargs="+", default=[100, 101, 102])
    parser.add_argument("--labels", type=int, nargs="+", default=[100, 300])
    parser.add_argument("--steps", type=int, default=3000)
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--out", type=Path, default=OUT, help="prefix of the two CSV files")
    args = parser.parse_args()
    os.environ.setdefault("MINARI_DATASETS_PATH", tempfile.mkdtemp())
    from pendulum_datasets import make_dataset

    make_dataset(DATASET, 10, 0.3, seed=0, other="random")
    jobs = [(m, n if m in LABELLED else 0, s, args.steps) for s in args.seeds for m in METHODS
            for n in (args.labels if m in LABELLED else [0])]  # fmt: skip
    rows, t0 = [], time.perf_counter()
    with ProcessPoolExecutor(args.workers) as pool:
        for r in pool.map(run_one, jobs):
            rows.append(r)
            print(f"{r['method']} labels {r['labels']} seed {r['seed']}: normalised "
                  f"{r['normalized_score']:.1f} (cpu {r['cpu_s']:.0f} s)", flush=True)  # fmt: skip
    lines = summary_table(rows)
    print("\n".join(" | ".join(line) for line in lines))
    cpu = sum(r["cpu_s"] for r in rows) / 60
    print(f"{len(rows)} runs, {cpu:.1f} CPU-minutes, {(time.perf_counter() - t0) / 60:.1f} "
          f"minutes wall, {os.cpu_count()} CPUs")  # fmt: skip
    args.out.parent.mkdir(parents=True, exist_ok=True)
    with open(f"{args.out}_runs.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, FIELDS)
        writer.writeheader()
        writer.writerows(rows)
    with open(f"{args.out}.csv", "w", newline="") as f:
        csv.writer(f).writerows(lines)
    print(f"wrote {args.out}.csv and {args.out}_runs.csv")


if __name__ == "__main__":
    main()
