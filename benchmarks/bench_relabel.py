"""Relabel 1,000,000 HalfCheetah transitions with the default reward ensemble (3 x 3x256).

Times :meth:`RewardModel.relabel` (the NumPy path, every BLAS thread) at a few chunk sizes,
and the torch model (the training reference, every torch thread) on the first
``--torch-share`` of the rows, scaled to the whole set. Prints the seconds and writes
``docs/results/speed_relabel.json``.

Usage: python benchmarks/bench_relabel.py [--transitions 1000000] [--chunks 1024 4096 8192]
"""

from __future__ import annotations

import argparse
import json
import os
import time
from datetime import UTC, datetime
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

from pbrl_gym import RewardModel
from pbrl_gym.reward_model import step_features
from pbrl_gym.spaces import FeatureEncoder

OUT = Path(__file__).resolve().parents[1] / "docs" / "results" / "speed_relabel.json"
RAW = Path(__file__).resolve().parent / "results" / "relabel.json"  # results_collect.py


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--env", default="HalfCheetah-v5")
    parser.add_argument("--transitions", type=int, default=1_000_000)
    parser.add_argument("--chunks", type=int, nargs="+", default=[1024, 4096, 8192])
    parser.add_argument("--torch-share", type=float, default=0.1)
    parser.add_argument("--out", type=Path, default=OUT)
    args = parser.parse_args()
    env = gym.make(args.env)
    model = RewardModel(FeatureEncoder(env.observation_space, env.action_space), seed=0)
    rng = np.random.default_rng(0)
    n = args.transitions
    obs = rng.normal(size=(n, *env.observation_space.shape)).astype(np.float32)
    act = rng.uniform(-1, 1, (n, *env.action_space.shape)).astype(np.float32)
    model.relabel(obs[:1000], act[:1000])  # warm-up
    load = os.getloadavg()[0]
    numpy_s = {}
    for chunk in args.chunks:
        t0 = time.perf_counter()
        rewards = model.relabel(obs, act, chunk_size=chunk)
        numpy_s[chunk] = time.perf_counter() - t0
        print(f"numpy, chunks of {chunk:6d}: {numpy_s[chunk]:6.2f} s")
    m = max(int(n * args.torch_share), 1)
    t0 = time.perf_counter()
    parts = []
    for i in range(0, m, 65536):
        j = min(i + 65536, m)
        x = step_features(obs[i:j], act[i:j], np.zeros(j - i, bool))
        parts.append(model.reference_member_rewards(x).mean(0))
    ref = np.concatenate(parts)
    torch_s = (time.perf_counter() - t0) * n / m
    print(f"torch reference ({m} rows, scaled to {n}): {torch_s:6.2f} s")
    np.testing.assert_allclose(rewards[:m], ref, atol=1e-5)
    best = min(numpy_s, key=numpy_s.get)
    fig = {
        "date": datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC"),
        "env": args.env,
        "transitions": n,
        "numpy_seconds_by_chunk": numpy_s,
        "best_chunk": best,
        "seconds": numpy_s[best],
        "torch_reference_seconds_scaled": torch_s,
        "torch_threads": torch.get_num_threads(),
        "cpu_count": os.cpu_count(),
        "load_average_1m": [load, os.getloadavg()[0]],
    }
    print(f"relabel {n} transitions: {numpy_s[best]:.2f} s (chunks of {best})")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(fig, indent=2) + "\n")
    print(f"wrote {args.out}")
    RAW.parent.mkdir(exist_ok=True)
    RAW.write_text(json.dumps(fig, indent=2))  # its "seconds" is what results_collect.py reads
    print(f"wrote {RAW}")


if __name__ == "__main__":
    main()
