"""Does a learned reward let agents reach a sparse goal? A held-out check of termination.

A goal-reaching line task made for this check (not used to tune anything): the agent starts at
0 and moves left or right (discrete) or by a step in [-1, 1] (continuous) on a line; reaching
``+goal`` ends the episode (``terminated``), and every step costs -1 (true reward), so the best
policy walks straight to the goal. Random play reaches it in only a few episodes. The agents
learn from 100 scripted labels; the learned reward is good only if it rates "the episode ended
at the goal" (the absorbing state, worth 0) above walking on.

Usage:
    python benchmarks/bench_termination.py --steps 20000 --seeds 0 \
        --out docs/results/termination.json

Prints, per algorithm, the share of evaluation episodes that reach the goal and their true and
learned returns, and writes them as JSON.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time

import gymnasium as gym
import numpy as np

GOAL, LIMIT = 15, 150


class SparseLine(gym.Env):
    """Walk from 0 to ``+GOAL`` on a line; -1 per step; the episode ends at the goal."""

    metadata = {"render_modes": []}

    def __init__(self, continuous: bool = False) -> None:
        self.continuous = continuous
        self.observation_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
        self.action_space = (
            gym.spaces.Box(-1.0, 1.0, (1,), np.float32) if continuous else gym.spaces.Discrete(2)
        )
        self.x = 0.0

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.x = 0.0
        return np.array([0.0], np.float32), {}

    def step(self, action):
        if self.continuous:
            move = float(np.clip(np.asarray(action, np.float64).reshape(-1)[0], -1.0, 1.0))
        else:
            move = 1.0 if int(action) == 1 else -1.0
        self.x = float(np.clip(self.x + move, -GOAL, GOAL))
        done = self.x >= GOAL
        return np.array([self.x / GOAL], np.float32), -1.0, done, False, {"success": float(done)}


def _register() -> None:
    for name, continuous in (("SparseLine-v0", False), ("SparseLineContinuous-v0", True)):
        env_id = f"pbrl-bench/{name}"
        if env_id not in gym.registry:
            gym.register(env_id, entry_point=SparseLine, max_episode_steps=LIMIT,
                         kwargs={"continuous": continuous})  # fmt: skip


RUNS = [
    ("pbrl-bench/SparseLine-v0", "dqn-true"),
    ("pbrl-bench/SparseLine-v0", "star-discrete"),
    ("pbrl-bench/SparseLine-v0", "pebble-discrete"),
    ("pbrl-bench/SparseLineContinuous-v0", "sac-true"),
    ("pbrl-bench/SparseLineContinuous-v0", "star"),
    ("pbrl-bench/SparseLineContinuous-v0", "pebble"),
]


def random_success(continuous: bool, episodes: int = 200, seed: int = 0) -> float:
    """Share of uniformly random episodes that reach the goal within the time limit."""
    env = gym.make(
        "pbrl-bench/SparseLineContinuous-v0" if continuous else "pbrl-bench/SparseLine-v0"
    )
    env.action_space.seed(seed)
    hits = 0
    for ep in range(episodes):
        env.reset(seed=seed + ep)
        done = False
        while not done:
            _, _, terminated, truncated, _ = env.step(env.action_space.sample())
            done = terminated or truncated
        hits += int(terminated)
    return hits / episodes


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=20_000)
    parser.add_argument("--seeds", type=str, default="0")
    parser.add_argument("--labels", type=int, default=100)
    parser.add_argument("--episodes", type=int, default=10, help="final evaluation episodes")
    parser.add_argument("--out", default="docs/results/termination.json")
    parser.add_argument(
        "--algos", nargs="+", choices=[a for _, a in RUNS], default=None,
        help="run only these (default: all); their rows replace the same rows of an existing --out",
    )  # fmt: skip
    args = parser.parse_args()
    _register()
    from agents.spec import TrainSpec
    from agents.train import train

    rows = []
    for continuous in (False, True):
        print(f"random play reaches the goal in {random_success(continuous):.0%} of episodes "
              f"({'continuous' if continuous else 'discrete'})", flush=True)  # fmt: skip
    for seed in [int(s) for s in args.seeds.split(",")]:
        for env_id, algo in RUNS:
            if args.algos is not None and algo not in args.algos:
                continue
            pref = {} if algo.endswith("-true") else {"max_feedback": args.labels,
                                                       "segment_length": 25}  # fmt: skip
            out = tempfile.mkdtemp(prefix=f"term-{algo}-")
            spec = TrainSpec(env=env_id, algo=algo, steps=args.steps, seed=seed, out=out,
                             preference=pref, eval_episodes=args.episodes, rerun=False,
                             progress=False)  # fmt: skip
            t0 = time.perf_counter()
            summary = train(spec)
            evals = [json.loads(line) for line in open(os.path.join(out, "metrics.jsonl"))]
            final = [r for r in evals if r["event"] == "eval"][-1]
            row = {
                "env": env_id, "algo": algo, "seed": seed, "steps": args.steps,
                "labels": summary.get("labels", 0.0),
                "success": final.get("eval/success_rate", float("nan")),
                "return_true": summary["eval/return_true"],
                "return_learned": summary.get("eval/return_learned", float("nan")),
                "minutes": (time.perf_counter() - t0) / 60,
            }  # fmt: skip
            rows.append(row)
            print(json.dumps(row), flush=True)
    random = {"discrete": random_success(False), "continuous": random_success(True)}
    result = {"random_success": random, "goal": GOAL, "limit": LIMIT, "runs": rows}
    if args.algos is not None and os.path.exists(args.out):  # keep the rows not run again
        with open(args.out, encoding="utf-8") as f:
            result = json.load(f)
        new = {(r["env"], r["algo"], r["seed"]): r for r in rows}
        old = [new.pop((r["env"], r["algo"], r["seed"]), r) for r in result["runs"]]
        result["runs"] = old + list(new.values())  # in place, new ones at the end
    with open(args.out, "w", encoding="utf-8") as f:
        json.dump(result, f, indent=2)


if __name__ == "__main__":
    main()
