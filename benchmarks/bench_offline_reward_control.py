"""How much the reward decides on a Pendulum ``medium`` dataset: IQL with the learned reward
(MR) against the same run with its relabelled rewards shuffled, shifted by one step or
sign-flipped, beside behaviour cloning and IQL on the true reward.

The dataset follows ``benchmarks/protocols/offline_table2.md``'s ``medium`` recipe, made anew:
a 6000-step ``pbrl-gym train --algo sac-true --env Pendulum-v1 --seed 0`` checkpoint, 20
episodes with action noise 0.6, normalised between -1250 (random policy) and the checkpoint's
noise-free mean return (10 episodes). 100 scripted pairs of 50-step segments, 3000 gradient
steps, 2x64 networks, lr 1e-3, seed 0 (the protocol's settings).

Usage: python benchmarks/bench_offline_reward_control.py [--out FILE]
(default: docs/results/offline_reward_control.json)
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
from collections.abc import Callable
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
from bench_offline import mean_return, run_settings, spoiled_rewards

OUT = Path(__file__).resolve().parents[1] / "docs" / "results" / "offline_reward_control.json"

CONTROLS: dict[str, Callable[[np.ndarray], np.ndarray]] = {
    "shuffled": lambda r: np.random.default_rng(0).permutation(r),
    "one step out": lambda r: np.roll(r, 1),
    "sign flipped": lambda r: -r,
}
"""Ways to spoil the relabelled rewards before IQL sees them."""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--out", type=Path, default=OUT)
    args = parser.parse_args()
    os.environ.setdefault("MINARI_DATASETS_PATH", tempfile.mkdtemp())
    import gymnasium as gym
    import torch

    import agents
    from agents.offline import load_minari, train_offline
    from agents.offline.collect import collect
    from pbrl_gym.cli import main as cli

    torch.set_num_threads(1)
    run = Path(tempfile.mkdtemp()) / "sac"
    cli(["train", "--algo", "sac-true", "--env", "Pendulum-v1", "--steps", "6000", "--seed", "0",
         "--no-rerun", "--no-progress", "--eval-episodes", "5", "--out", str(run)])  # fmt: skip
    expert = agents.load(run / "checkpoint.pt")
    ref_max = mean_return(lambda o: expert.predict(o, deterministic=True),
                           gym.make("Pendulum-v1"), 10, 50_000)  # fmt: skip
    collect(run / "checkpoint.pt", "bench/pendulum/medium-v0", episodes=20, noise=0.6, seed=0,
            ref_min_score=-1250.0, ref_max_score=ref_max)  # fmt: skip
    ds = load_minari("bench/pendulum/medium-v0")
    kwargs = run_settings("Pendulum-v1", steps=3000, seed=0)
    scores = {
        "bc": train_offline(ds, algo="bc", **kwargs)["eval/normalized_score"],
        "iql (true reward)": train_offline(ds, algo="iql", **kwargs)["eval/normalized_score"],
        "mr": train_offline(ds, algo="mr", feedback=100, **kwargs)["eval/normalized_score"],
    }
    for name, spoil in CONTROLS.items():
        with spoiled_rewards(spoil):
            out = train_offline(ds, algo="mr", feedback=100, **kwargs)
        scores[f"mr, rewards {name}"] = out["eval/normalized_score"]
    print(f"expert checkpoint (ref_max): {ref_max:.1f}")
    for name, score in scores.items():
        print(f"{name:28s} {score:7.1f}")
    summary = {"date": datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC"),
               "cpu_count": os.cpu_count(), "ref_max": ref_max,
               "normalized_scores": scores}  # fmt: skip
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(summary, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
