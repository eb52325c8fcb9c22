"""Offline STAR against MR, IQL and TD3+BC on datasets collected here (Table 2's layout).

Protocols: ``benchmarks/protocols/offline_table2.md`` (Pendulum-v1, the default ``--env``) and
``benchmarks/protocols/offline_table2_hopper.md`` (``--env Hopper-v5``). Two stages:

1. ``--make-datasets``: from an "expert" and an "early" ``pbrl-gym train --algo sac-true``
   checkpoint of the env, write the Minari datasets (under ``MINARI_DATASETS_PATH``) of
   :data:`PLANS`, with reference scores ``ref_min`` and ``ref_max``: for Pendulum-v1 the mean
   return of the uniform random policy and of the expert checkpoint without noise (10 episodes
   each); for Hopper-v5 D4RL's hopper references (-20.27 and 3234.3), so that scores read as
   D4RL-normalised ones:

   - Pendulum-v1: ``pbrl/pendulum/medium-v0`` (medium-like), 20 episodes of the expert with
     action noise 0.6; ``pbrl/pendulum/medium-replay-v0`` (medium-replay-like), 7 episodes of
     the early checkpoint (noise 0.3), 7 of the expert with noise 1.0 and 6 with noise 0.3.
   - Hopper-v5: ``pbrl/hopper/medium-v0``, 50 episodes of the expert with noise 0.1;
     ``pbrl/hopper/medium-replay-v0``, 17 early (noise 0.3), 17 expert (noise 0.5) and 16
     expert (noise 0.1).

2. Runs: every dataset x algorithm x seed with :func:`agents.offline.train_offline`, in
   ``--workers`` processes; prints the normalised-score table (mean +- std over seeds) and
   writes ``benchmarks/results/offline_table2.json`` (every run) and ``.csv`` (the table).
   ``--from-log LOG`` rebuilds both from the per-run lines a stopped run printed.

Usage:
    python benchmarks/bench_offline.py [--env ENV] --make-datasets --expert RUN/checkpoint.pt \\
        --early RUN2/checkpoint.pt
    python benchmarks/bench_offline.py [--env ENV] --seeds 0 1 2 --steps 3000 --workers 4
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import json
import os
import re
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

PLANS = {
    "Pendulum-v1": {
        "datasets": {
            "pbrl/pendulum/medium-v0": [("expert", 0.6, 20)],
            "pbrl/pendulum/medium-replay-v0": [("early", 0.3, 7), ("expert", 1.0, 7),
                                               ("expert", 0.3, 6)],
        },
        "ref": None,  # measured: random policy and expert checkpoint
        "hidden_sizes": (64, 64), "lr": 1e-3, "out": "benchmarks/results/offline_table2",
    },
    "Hopper-v5": {
        "datasets": {
            "pbrl/hopper/medium-v0": [("expert", 0.1, 50)],
            "pbrl/hopper/medium-replay-v0": [("early", 0.3, 17), ("expert", 0.5, 17),
                                             ("expert", 0.1, 16)],
        },
        "ref": {"ref_min_score": -20.272305, "ref_max_score": 3234.3},  # D4RL's hopper
        "hidden_sizes": (256, 256), "lr": 3e-4,
        "out": "benchmarks/results/offline_table2_hopper",
    },
}  # fmt: skip
"""Per env: datasets (id -> (checkpoint, noise, episodes) parts), references, agent settings."""
ALGOS = ("iql", "td3bc", "mr", "star")
COLUMNS = {
    "iql": "IQL (reward)",
    "td3bc": "TD3+BC (reward)",
    "mr": "MR",
    "star": "STAR",
    "bc": "BC",
}


def mean_return(policy, env, episodes: int, seed: int) -> float:
    """Mean true return of ``policy`` (no action noise) over ``episodes`` episodes reset with
    seeds ``seed``, ``seed + 1``, ..."""
    from agents.offline.collect import episode_buffer

    rng = np.random.default_rng(seed)
    bufs = [episode_buffer(policy, env, 0.0, rng, seed + i, i) for i in range(episodes)]
    return float(np.mean([np.sum(b.rewards) for b in bufs]))


def make_datasets(env_id: str, expert: str, early: str) -> dict[str, float]:
    """Write the datasets of ``PLANS[env_id]`` from the two checkpoints; returns the references."""
    import gymnasium as gym
    import minari
    from minari.data_collector import EpisodeBuffer

    import agents
    from agents.offline.collect import episode_buffer

    env = gym.make(env_id)
    exp_agent, early_agent = agents.load(expert), agents.load(early)
    policies = {
        "expert": lambda o: exp_agent.predict(o, deterministic=True),
        "early": lambda o: early_agent.predict(o, deterministic=True),
    }
    space = env.action_space
    noise_rng = np.random.default_rng(0)
    random_pi = lambda o: noise_rng.uniform(space.low, space.high)  # noqa: E731
    ref = PLANS[env_id]["ref"] or {
        "ref_min_score": mean_return(random_pi, env, 10, 50_000),
        "ref_max_score": mean_return(policies["expert"], env, 10, 50_000),
    }
    for k, (dataset_id, plan) in enumerate(PLANS[env_id]["datasets"].items()):
        rng = np.random.default_rng(k)
        bufs: list[EpisodeBuffer] = []
        for name, noise, episodes in plan:
            for _ in range(episodes):
                i = len(bufs)
                bufs.append(episode_buffer(policies[name], env, noise, rng, 1000 * k + i, i))
        minari.create_dataset_from_buffers(
            dataset_id, bufs, env=env.spec, algorithm_name="sac-true checkpoints + noise",
            author="pbrl-gym", author_email="none", code_permalink="none",
            description=str(plan), **ref,
        )  # fmt: skip
        returns = [float(np.sum(b.rewards)) for b in bufs]
        steps = sum(len(b.rewards) for b in bufs)
        print(f"{dataset_id}: {len(bufs)} episodes, {steps} steps, mean return "
              f"{np.mean(returns):.1f}")  # fmt: skip
    print(json.dumps(ref))
    return ref


def run_settings(env_id: str, steps: int, seed: int) -> dict:
    """The protocol's ``train_offline`` keyword arguments for ``env_id`` (labels aside)."""
    from agents.offline import OfflineConfig
    from pbrl_gym import PreferenceConfig

    plan = PLANS[env_id]
    return {
        "steps": steps, "seed": seed, "segment_length": 50, "eval_episodes": 10,
        "agent_config": OfflineConfig(hidden_sizes=plan["hidden_sizes"], lr=plan["lr"]),
        "reward_config": PreferenceConfig(reward_hidden_sizes=(64, 64, 64)),
    }  # fmt: skip


@contextlib.contextmanager
def spoiled_rewards(spoil):
    """Within the block, ``train_offline`` hands IQL ``spoil(rewards)`` instead of the rewards
    relabelled by the learned model (a control for how much the reward decides)."""
    import agents.offline.train as offline_train

    relabel = offline_train.relabel
    offline_train.relabel = lambda d, m: spoil(relabel(d, m))
    try:
        yield
    finally:
        offline_train.relabel = relabel


def run_one(job: tuple[str, str, str, int, int, int]) -> dict:
    """One ``train_offline`` run (in a worker process)."""
    import torch

    torch.set_num_threads(1)
    from agents.offline import train_offline

    env_id, dataset, algo, seed, steps, feedback = job
    t0 = time.process_time()
    out = train_offline(dataset, algo=algo, feedback=feedback, **run_settings(env_id, steps, seed))
    return {"dataset": dataset, "algo": algo, "seed": seed, "cpu_s": time.process_time() - t0,
            **out}  # fmt: skip


def table(rows: list[dict], datasets: list[str]) -> list[list[str]]:
    """Datasets x algorithms: ``mean +- std`` of the normalised score over seeds."""
    algos = [a for a in COLUMNS if any(r["algo"] == a for r in rows)]
    out = [["Dataset", *[COLUMNS[a] for a in algos]]]
    for d in datasets:
        line = [d]
        for a in algos:
            s = [r["eval/normalized_score"] for r in rows if r["dataset"] == d and r["algo"] == a]
            line.append(f"{np.mean(s):.1f} ± {np.std(s):.1f} (n={len(s)})" if s else "-")
        out.append(line)
    return out


_LINE = re.compile(
    r"^(?P<dataset>\S+) (?P<algo>\S+) seed (?P<seed>\d+): normalised (?P<norm>-?[\d.]+) "
    r"\(return (?P<ret>-?[\d.]+), cpu (?P<cpu>\d+) s\)$"
)


def rows_from_log(path: str) -> list[dict]:
    """The runs printed by an earlier (possibly stopped) invocation."""
    rows = []
    for line in Path(path).read_text().splitlines():
        m = _LINE.match(line.strip())
        if m:
            row = {"dataset": m["dataset"], "algo": m["algo"], "seed": int(m["seed"])}
            row |= {"eval/normalized_score": float(m["norm"]), "eval/return_true": float(m["ret"])}
            rows.append(row | {"cpu_s": float(m["cpu"])})
    return rows


def write(rows: list[dict], out: str, meta: dict, datasets: list[str]) -> None:
    """Print the table and write ``out.json`` (runs) and ``out.csv`` (table)."""
    lines = table(rows, datasets)
    print("\n".join(" | ".join(line) for line in lines))
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    Path(out + ".json").write_text(json.dumps({"meta": meta, "runs": rows}, indent=1))
    with open(out + ".csv", "w", newline="") as f:
        csv.writer(f).writerows(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--env", default="Pendulum-v1", choices=sorted(PLANS))
    parser.add_argument("--make-datasets", action="store_true")
    parser.add_argument("--expert", help="checkpoint of the expert sac-true run")
    parser.add_argument("--early", help="checkpoint of the early sac-true run")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--steps", type=int, default=3000)
    parser.add_argument("--feedback", type=int, default=100)
    parser.add_argument("--algos", nargs="+", default=list(ALGOS), choices=sorted(COLUMNS))
    parser.add_argument("--workers", type=int, default=4)
    parser.add_argument("--out", help="results prefix (default: the env's, see PLANS)")
    parser.add_argument("--from-log", metavar="LOG", help="rebuild the table from printed runs")
    args = parser.parse_args()
    plan = PLANS[args.env]
    datasets = list(plan["datasets"])
    out = args.out or plan["out"]
    if args.from_log:
        rows = rows_from_log(args.from_log)
        meta = {"steps": args.steps, "feedback": args.feedback, "from_log": args.from_log}
        meta["cpu_minutes"] = sum(r["cpu_s"] for r in rows) / 60
        write(rows, out, meta, datasets)
        return
    if args.make_datasets:
        make_datasets(args.env, args.expert, args.early)
        return
    jobs = [(args.env, d, a, s, args.steps, args.feedback) for s in args.seeds
            for d in datasets for a in args.algos]  # fmt: skip
    rows: list[dict] = []
    t0 = time.perf_counter()
    with ProcessPoolExecutor(args.workers) as pool:
        for r in pool.map(run_one, jobs):
            rows.append(r)
            print(f"{r['dataset']} {r['algo']} seed {r['seed']}: normalised "
                  f"{r['eval/normalized_score']:.1f} (return {r['eval/return_true']:.1f}, "
                  f"cpu {r['cpu_s']:.0f} s)", flush=True)  # fmt: skip
    wall = time.perf_counter() - t0
    cpu = sum(r["cpu_s"] for r in rows)
    print(f"{len(rows)} runs, {cpu / 60:.1f} CPU-minutes, {wall / 60:.1f} minutes wall")
    meta = {"env": args.env, "steps": args.steps, "feedback": args.feedback, "seeds": args.seeds}
    meta |= {"cpu_minutes": cpu / 60, "wall_minutes": wall / 60, "host_cpus": os.cpu_count()}
    write(rows, out, meta, datasets)


if __name__ == "__main__":
    main()
