"""Training speed of ``pbrl-gym train`` against Stable-Baselines3, a profile, and peak memory.

Three parts, each writing its figures into ``docs/results/speed_train_<part>.json``:

- ``speed``: ``pbrl-gym train`` with ``sac-true``, ``pebble`` and ``star`` on HalfCheetah-v5 and
  Stable-Baselines3's SAC and TD3 with the same sizes (2x256 networks, batch 256, one gradient
  step per env step after the same number of random steps, target update every 2 critic steps,
  one torch thread), ``--steps`` env steps each. The runs alternate, ``--rounds`` times, in one
  process, so load on a shared machine hits them alike; each ratio is taken within a round and
  the median over rounds is reported. A ``pbrl-gym train`` run is timed from the call to its
  return (env creation, training, one final evaluation episode); an SB3 run from model
  construction to the end of ``learn``.
- ``profile``: one ``pbrl-gym train`` run of ``--profile-algo`` under cProfile, its time split
  into env, reward model (per-step inference, training, relabelling), agent updates, acting,
  replay sampling and logging.
- ``memory``: peak resident memory (``ru_maxrss``) of ``pbrl-gym train`` runs in fresh
  processes: STAR on dm_control cheetah-run for 100k steps (or, with smaller
  ``--memory-steps``, a linear extrapolation to 100k that says so) and STAR on Sokoban (a graph
  replay memory).

Usage: python benchmarks/bench_train_speed.py [--parts speed profile memory] [--steps 3000]
"""

from __future__ import annotations

import argparse
import contextlib
import cProfile
import io
import json
import os
import pstats
import subprocess
import sys
import tempfile
import time
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

OUT = Path(__file__).resolve().parents[1] / "docs" / "results"
ALGOS = ("sac-true", "pebble", "star")
SB3 = ("sb3-sac", "sb3-td3")
# (label, substring of the file, function name) whose cumulative time makes up each share
PROFILE_PARTS = {
    "env (raw step)": [("half_cheetah_v5.py", "step")],
    "reward: per-step inference": [("reward_model.py", "step_reward")],
    "reward: training": [("reward_model.py", "train")],
    "reward: relabelling": [("base.py", "relabel")],
    "updates": [("sac.py", "update"), ("td3.py", "update"), ("conservative.py", "update")],
    "replay sampling": [("base.py", "_sample")],
    "acting": [("sac.py", "act"), ("td3.py", "act")],
    "logging": [("train.py", "__call__")],
}


def cli_train(algo: str, env: str, steps: int, out: str, seed: int = 0) -> None:
    """``pbrl-gym train`` in this process (no recording, no progress bar, one eval episode)."""
    from pbrl_gym.cli import main

    argv = ["train", "--env", env, "--algo", algo, "--steps", str(steps), "--seed", str(seed),
            "--out", out, "--no-rerun", "--no-progress", "--eval-episodes", "1",
            "--eval-every", str(steps)]  # fmt: skip
    with contextlib.redirect_stdout(io.StringIO()):
        main(argv)


def sb3_train(name: str, env_id: str, steps: int, learning_starts: int) -> None:
    """SB3's SAC or TD3 with the sizes of ``pbrl-gym train``'s defaults."""
    import gymnasium as gym
    from stable_baselines3 import SAC, TD3

    env = gym.make(env_id)
    common = dict(
        learning_rate=3e-4, buffer_size=max(steps, 1000), learning_starts=learning_starts,
        batch_size=256, tau=0.005, gamma=0.99, train_freq=1, gradient_steps=1,
        policy_kwargs={"net_arch": [256, 256]}, seed=0, device="cpu", verbose=0,
    )  # fmt: skip
    if name == "sb3-sac":
        model = SAC("MlpPolicy", env, ent_coef="auto_0.1", target_update_interval=2, **common)
    else:
        model = TD3("MlpPolicy", env, policy_delay=2, **common)
    model.learn(steps)


def part_speed(args: argparse.Namespace) -> dict:
    import torch

    from agents.train import schedule_for

    torch.set_num_threads(1)
    starts = schedule_for(args.steps)["seed_steps"]
    seconds: dict[str, list[float]] = {k: [] for k in (*ALGOS, *SB3)}
    for r in range(args.rounds):
        for name in seconds:
            with tempfile.TemporaryDirectory() as out:
                t0 = time.perf_counter()
                if name in SB3:
                    sb3_train(name, args.env, args.steps, starts)
                else:
                    cli_train(name, args.env, args.steps, out)
                seconds[name].append(time.perf_counter() - t0)
            print(f"round {r}: {name:9s} {seconds[name][-1]:7.1f} s", flush=True)
    sec = {k: np.array(v) for k, v in seconds.items()}
    fig = {
        "env": args.env,
        "steps": args.steps,
        "learning_starts": starts,
        "rounds": args.rounds,
        "seconds": {k: v.tolist() for k, v in sec.items()},
        "steps_per_s_median": {k: float(args.steps / np.median(v)) for k, v in sec.items()},
        "sac_true_speedup_vs_sb3_sac": float(np.median(sec["sb3-sac"] / sec["sac-true"])),
        "star_vs_sb3_td3": float(np.median(sec["sb3-td3"] / sec["star"])),
        "star_overhead_vs_pebble_pct": float(100 * np.median(sec["star"] / sec["pebble"] - 1)),
    }
    print(f"{'run':9s} {'steps/s':>8s}")
    for k, v in fig["steps_per_s_median"].items():
        print(f"{k:9s} {v:8.1f}")
    print(f"sac-true / sb3-sac speed: {fig['sac_true_speedup_vs_sb3_sac']:.2f}x")
    print(f"star over pebble per env step: {fig['star_overhead_vs_pebble_pct']:+.1f}%")
    return fig


def part_profile(args: argparse.Namespace) -> dict:
    import torch

    torch.set_num_threads(1)
    prof = cProfile.Profile()
    with tempfile.TemporaryDirectory() as out:
        t0 = time.perf_counter()
        prof.runcall(cli_train, args.profile_algo, args.env, args.steps, out)
        wall = time.perf_counter() - t0
    stats = pstats.Stats(prof).stats  # (file, line, name) -> (cc, nc, tt, cum, callers)
    shares = {}
    for label, keys in PROFILE_PARTS.items():
        shares[label] = sum(
            cum
            for (path, _, func), (_, _, _, cum, _) in stats.items()
            if any(path.endswith(f) and func == name for f, name in keys)
        )  # cProfile's cumulative time already counts a recursive call once
    profiled = sum(shares.values())
    shares["other (loop, wrapper, replay add, final eval)"] = max(wall - profiled, 0.0)
    print(f"profile of {args.profile_algo}, {args.steps} steps, {wall:.1f} s under cProfile")
    for k, v in shares.items():
        print(f"  {k:46s} {v:7.2f} s {100 * v / wall:5.1f}%")
    return {"algo": args.profile_algo, "steps": args.steps, "wall_s": wall,
            "seconds": shares}  # fmt: skip


def peak_rss_mb(algo: str, env: str, steps: int) -> float:
    """Peak RSS (MB) of a ``pbrl-gym train`` run in a fresh process."""
    code = (
        "import resource, sys, tempfile\n"
        "sys.path.insert(0, sys.argv[5])\n"
        "from bench_train_speed import cli_train\n"
        "with tempfile.TemporaryDirectory() as out:\n"
        "    cli_train(sys.argv[1], sys.argv[2], int(sys.argv[3]), out)\n"
        "print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)\n"
    )
    here = str(Path(__file__).resolve().parent)
    res = subprocess.run(
        [sys.executable, "-c", code, algo, env, str(steps), "x", here],
        capture_output=True, text=True, check=True,
    )  # fmt: skip
    return int(res.stdout.strip().splitlines()[-1]) / 1024.0  # Linux reports KiB


def part_memory(args: argparse.Namespace) -> dict:
    cheetah = "dm_control/cheetah-run-v0"
    rows = {}
    for steps in args.memory_steps:
        rows[f"star {cheetah} {steps} steps"] = peak_rss_mb("star", cheetah, steps)
        print(f"star {cheetah} {steps} steps: {rows[f'star {cheetah} {steps} steps']:.0f} MB")
    fig: dict = {"peak_rss_mb": rows}
    if max(args.memory_steps) < 100_000 and len(args.memory_steps) >= 2:
        small, large = sorted(args.memory_steps)[-2:]
        a, b = rows[f"star {cheetah} {small} steps"], rows[f"star {cheetah} {large} steps"]
        slope = (b - a) / (large - small)
        fig["cheetah_run_100k_extrapolated_mb"] = b + slope * (100_000 - large)
        fig["cheetah_run_kb_per_step"] = 1024 * slope
        print(
            f"star {cheetah} 100k steps, extrapolated linearly: "
            f"{fig['cheetah_run_100k_extrapolated_mb']:.0f} MB ({1024 * slope:.2f} KB per step)"
        )
    if args.sokoban_steps:
        sokoban = f"star {args.sokoban} {args.sokoban_steps} steps (graph)"
        rows[sokoban] = peak_rss_mb("star", args.sokoban, args.sokoban_steps)
        print(f"{sokoban}: {rows[sokoban]:.0f} MB")
    return fig


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--parts", nargs="+", default=["speed", "profile", "memory"])
    parser.add_argument("--env", default="HalfCheetah-v5")
    parser.add_argument("--steps", type=int, default=3000)
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--profile-algo", default="star")
    parser.add_argument(
        "--memory-steps",
        type=int,
        nargs="+",
        default=[100_000],
        help="budgets of the cheetah-run STAR runs (below 100k: extrapolated)",
    )
    parser.add_argument("--sokoban", default="pbrl/Sokoban-Push-5x5-1-v0")
    parser.add_argument("--sokoban-steps", type=int, default=5000, help="0: no Sokoban run")
    parser.add_argument("--out", type=Path, default=OUT, help="folder of the JSON summaries")
    args = parser.parse_args()
    for part in args.parts:
        load = os.getloadavg()[0]
        fig = {"speed": part_speed, "profile": part_profile, "memory": part_memory}[part](args)
        fig["date"] = datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC")
        fig["cpu_count"] = os.cpu_count()
        fig["load_average_1m"] = [load, os.getloadavg()[0]]  # at the start and the end
        path = args.out / f"speed_train_{part}.json"
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(fig, indent=2) + "\n")
        print(f"wrote {path}")


if __name__ == "__main__":
    main()
