"""Per-step overhead of PreferenceEnv / PreferenceVectorEnv over the raw env.

Prints, for HalfCheetah-v5 with the default 3x256 ensemble of 3 members, the time per env step of
the raw env and of the wrapped env, and their ratio (aim: <= 1.6x single, <= 1.2x per env-step in
a vector env of 16). Saves the figures to benchmarks/results/step_overhead.json.

Usage: python benchmarks/bench_step_overhead.py [--steps 20000] [--num-envs 16]
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

from pbrl_gym import PreferenceEnv, PreferenceVectorEnv


def time_single(env: gym.Env, actions: np.ndarray) -> float:
    env.reset(seed=0)
    t0 = time.perf_counter()
    for a in actions:
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset()
    return (time.perf_counter() - t0) / len(actions)


def time_vector(venv, actions: np.ndarray) -> float:
    venv.reset(seed=0)
    t0 = time.perf_counter()
    for a in actions:
        venv.step(a)
    return (time.perf_counter() - t0) / (len(actions) * venv.num_envs)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--env", default="HalfCheetah-v5")
    parser.add_argument("--steps", type=int, default=20000)
    parser.add_argument("--num-envs", type=int, default=16)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    probe = gym.make(args.env)
    low, high = probe.action_space.low, probe.action_space.high
    actions = rng.uniform(low, high, (args.steps, *probe.action_space.shape)).astype(np.float32)
    raw_t, wrap_t = [], []
    for _ in range(args.repeats):  # interleave to share machine noise
        raw_t.append(time_single(gym.make(args.env), actions))
        wrap_t.append(time_single(PreferenceEnv(gym.make(args.env), seed=0), actions))
    n = args.num_envs
    vsteps = max(args.steps // n, 50)
    vact = rng.uniform(low, high, (vsteps, n, *probe.action_space.shape)).astype(np.float32)
    vraw_t, vwrap_t = [], []
    for _ in range(args.repeats):
        vraw_t.append(time_vector(gym.make_vec(args.env, num_envs=n), vact))
        vwrap_t.append(
            time_vector(PreferenceVectorEnv(gym.make_vec(args.env, num_envs=n), seed=0), vact)
        )
    fig = {
        "env": args.env,
        "cpu_count": os.cpu_count(),
        "single_raw_us": 1e6 * min(raw_t),
        "single_wrapped_us": 1e6 * min(wrap_t),
        "single_ratio": min(wrap_t) / min(raw_t),
        "vector_num_envs": n,
        "vector_raw_us_per_env_step": 1e6 * min(vraw_t),
        "vector_wrapped_us_per_env_step": 1e6 * min(vwrap_t),
        "vector_ratio": min(vwrap_t) / min(vraw_t),
    }
    for k, v in fig.items():
        print(f"{k:32s} {v:.3f}" if isinstance(v, float) else f"{k:32s} {v}")
    out = Path(__file__).parent / "results" / "step_overhead.json"
    out.parent.mkdir(exist_ok=True)
    out.write_text(json.dumps(fig, indent=2))


if __name__ == "__main__":
    main()
