"""Relabel 1,000,000 HalfCheetah transitions with the default reward ensemble.

Prints the seconds taken (aim: <= 15 s on 2 cores) and saves benchmarks/results/relabel.json.

Usage: python benchmarks/bench_relabel.py [--transitions 1000000]
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

from pbrl_gym import RewardModel
from pbrl_gym.spaces import FeatureEncoder


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--env", default="HalfCheetah-v5")
    parser.add_argument("--transitions", type=int, default=1_000_000)
    parser.add_argument("--chunk-size", type=int, default=65536)
    args = parser.parse_args()
    env = gym.make(args.env)
    model = RewardModel(FeatureEncoder(env.observation_space, env.action_space), seed=0)
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(args.transitions, *env.observation_space.shape)).astype(np.float32)
    act = rng.uniform(-1, 1, (args.transitions, *env.action_space.shape)).astype(np.float32)
    model.relabel(obs[:1000], act[:1000])  # warm-up
    t0 = time.perf_counter()
    rewards = model.relabel(obs, act, chunk_size=args.chunk_size)
    seconds = time.perf_counter() - t0
    assert rewards.shape == (args.transitions,) and np.isfinite(rewards).all()
    fig = {
        "env": args.env,
        "transitions": args.transitions,
        "seconds": seconds,
        "transitions_per_s": args.transitions / seconds,
        "torch_threads": torch.get_num_threads(),
        "cpu_count": os.cpu_count(),
    }
    for k, v in fig.items():
        print(f"{k:20s} {v:.3f}" if isinstance(v, float) else f"{k:20s} {v}")
    out = Path(__file__).parent / "results" / "relabel.json"
    out.parent.mkdir(exist_ok=True)
    out.write_text(json.dumps(fig, indent=2))


if __name__ == "__main__":
    main()
