"""Training time per env step of STAR vs its TD3 backbone without PR vs PEBBLE (paper: STAR
costs +2.5% over PEBBLE; target here <= +10%).

Each agent is first brought past pre-training and its single feedback round; then timed
chunks of ``--chunk`` steps alternate between the agents (so load changes on a shared machine
hit all of them alike) for ``--rounds`` rounds. One torch thread.

Example:
    python benchmarks/bench_star_overhead.py --rounds 5 --chunk 300
"""

from __future__ import annotations

import argparse
import json
import os
import time
from dataclasses import replace

import torch

from agents.common.envs import make_env
from agents.pebble import PEBBLE
from agents.star import STAR

__all__ = ["main"]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--env", default="HalfCheetah-v5")
    p.add_argument("--rounds", type=int, default=5)
    p.add_argument("--chunk", type=int, default=300)
    p.add_argument("--out", default="benchmarks/results/star_overhead.json")
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    pref = {"max_feedback": 10, "reward_updates": 20}
    sched = {"seed_steps": 300, "pretrain_steps": 300, "feedback_every": 10**9}
    agents = {
        "star (td3 + PR)": STAR(make_env(args.env, preference=pref, seed=0),
                                replace(STAR.default_config(), **sched), seed=0),
        "star-no-pr (td3)": STAR(make_env(args.env, preference=pref, seed=0),
                                 replace(STAR.default_config(), star=None, **sched), seed=0),
        "pebble (sac)": PEBBLE(make_env(args.env, preference=pref, seed=0),
                               replace(PEBBLE.default_config(), **sched), seed=0),
    }  # fmt: skip
    for a in agents.values():
        a.learn(a.cfg.learn_start + 50)
    spent = dict.fromkeys(agents, 0.0)
    for _ in range(args.rounds):
        for name, a in agents.items():
            t = time.perf_counter()
            a.learn(a.num_steps + args.chunk)
            spent[name] += time.perf_counter() - t
    n = args.rounds * args.chunk
    ms = {k: 1000 * v / n for k, v in spent.items()}
    base = ms["pebble (sac)"]
    td3 = ms["star-no-pr (td3)"]
    res = {"env": args.env, "steps_timed_per_agent": n, "ms_per_step": ms,
           "star_vs_pebble_pct": 100 * (ms["star (td3 + PR)"] / base - 1),
           "star_vs_td3_backbone_pct": 100 * (ms["star (td3 + PR)"] / td3 - 1)}  # fmt: skip
    for k, v in ms.items():
        print(f"{k:20s} {v:7.2f} ms / env step")
    print(f"STAR vs PEBBLE: {res['star_vs_pebble_pct']:+.1f}%   "
          f"STAR vs its TD3 backbone: {res['star_vs_td3_backbone_pct']:+.1f}%")  # fmt: skip
    os.makedirs(os.path.dirname(args.out), exist_ok=True)
    with open(args.out, "w") as f:
        json.dump(res, f, indent=2)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
