"""STAR's TD3 backbone on Pendulum-v1 from 50 scripted labels: which switches change the outcome.

The configuration of ``tests/agents/test_star_learning.py`` (8000 steps, 2x128 networks, batch
128, 1000 random + 1000 pre-training steps, feedback every 1000 steps, segments of 50, 100
reward epochs), one variant per run, each evaluated (10 episodes, seeds 123-132, true reward)
every 2000 steps. A variant is a JSON object of overrides: top-level ``AgentConfig`` fields, plus
``"td3"``/``"star"`` sub-objects and ``"labels"``/``"queries"``/``"sampler"`` for the
PreferenceEnv (the sampler defaults to ``"disagreement"``, the library default).

Usage:
    python benchmarks/bench_star_pendulum.py --seeds 0 1
    python benchmarks/bench_star_pendulum.py --diagnose --seeds 0   # TD3 vs SAC reward quality
    python benchmarks/bench_star_pendulum.py --variants '{"td3": {"exploration_noise": 0.3}}'

Results go to ``benchmarks/results/star_pendulum.json`` (and are printed as a table).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import time

import numpy as np
import torch

from agents import STAR, evaluate
from agents.common.envs import make_env
from agents.star import SAC_VARIANT

__all__ = ["main", "run_variant", "DEFAULT_VARIANTS"]

DEFAULT_VARIANTS: dict[str, dict] = {
    "default (TD3, pre-activation penalty)": {},
    "no pre-training": {"pretrain_steps": 0},
    "actor reset after pre-training": {"reset_actor": True},
    "no pre-activation penalty": {"td3": {"preact_penalty": 0.0}},
    "exploration noise 0.3": {"td3": {"exploration_noise": 0.3}},
    "exploration noise 0.5": {"td3": {"exploration_noise": 0.5}},
    "eta 1.0": {"star": {"eta": 1.0}},
    "200 labels, 25 per round": {"labels": 200, "queries": 25},
    "SAC backbone (reference)": dict(SAC_VARIANT),
    "uniform query sampling": {"sampler": "uniform"},
    "pink noise 0.3": {"td3": {"noise_exponent": 1.0, "exploration_noise": 0.3}},
}


def run_variant(
    overrides: dict, seed: int, steps: int = 8000, every: int = 2000, logger=None
) -> list[float]:
    """Train STAR with ``overrides`` and return the true evaluation return every ``every`` steps.

    ``logger(agent, event, step, info)`` sees every agent event (``--diagnose`` uses it)."""
    over = dict(overrides)
    td3, star = over.pop("td3", {}), over.pop("star", {})
    labels, queries = over.pop("labels", 50), over.pop("queries", 10)
    sampler = over.pop("sampler", "disagreement")
    cfg = STAR.default_config().scaled(
        (128, 128), 128, seed_steps=1000, pretrain_steps=1000, feedback_every=1000
    )
    cfg = dataclasses.replace(
        cfg, td3=dataclasses.replace(cfg.td3, **td3),
        star=dataclasses.replace(cfg.star, **star), **over,
    )  # fmt: skip
    pref = {"max_feedback": labels, "queries_per_feedback": queries, "reward_updates": 100,
            "segment_length": 50, "sampler": sampler}  # fmt: skip
    agent = STAR(make_env("Pendulum-v1", preference=pref, seed=seed), cfg, seed=seed)
    log = None if logger is None else (lambda *a: logger(agent, *a))
    evals = []
    for stop in range(every, steps + 1, every):
        agent.learn(stop, logger=log)
        res = evaluate(agent, make_env("Pendulum-v1"), episodes=10, seed=123)
        evals.append(round(res.summary()["eval/return_true"], 1))
    return evals


def _diagnose(agent, event: str, step: int, info: dict) -> None:
    # After each feedback round (and its relabelling): how well the learned reward over the whole
    # replay buffer tracks the true reward, and how varied the last 1000 executed actions were.
    if event != "feedback":
        return
    rep, n = agent.replay, agent.replay.size
    corr = float(np.corrcoef(rep.reward[:n], rep.true_reward[:n])[0, 1])
    recent = rep.act[max(0, n - 1000) : n]
    print(f"  step {step}: labels {info['labels']:.0f}, corr(learned, true) over replay "
          f"{corr:+.3f}, last 1000 actions mean {recent.mean():+.3f} std {recent.std():.3f}",
          flush=True)  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    p.add_argument("--variants", nargs="*", default=None, help="JSON override objects")
    p.add_argument("--out", default="benchmarks/results/star_pendulum.json")
    p.add_argument(
        "--diagnose",
        action="store_true",
        help="TD3 vs SAC backbone: learned-reward quality after every feedback round",
    )
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    if args.diagnose:
        for name, over in (("TD3 (default)", {}), ("SAC", dict(SAC_VARIANT))):
            for seed in args.seeds:
                print(f"{name}, seed {seed}:", flush=True)
                evals = run_variant(over, seed, steps=6000, logger=_diagnose)
                print(f"  true return at 2k / 4k / 6k steps: {evals}", flush=True)
        return 0
    variants = {v: json.loads(v) for v in args.variants} if args.variants else DEFAULT_VARIANTS
    rows = []
    for name, over in variants.items():
        for seed in args.seeds:
            t0 = time.perf_counter()
            evals = run_variant(over, seed)
            rows.append({"variant": name, "overrides": over, "seed": seed, "evals": evals,
                         "wall_s": round(time.perf_counter() - t0, 1)})  # fmt: skip
            print(json.dumps(rows[-1]), flush=True)
    print("\n| variant | seed | true return at 2000 / 4000 / 6000 / 8000 steps |\n|---|---|---|")
    for r in rows:
        print(f"| {r['variant']} | {r['seed']} | {' / '.join(f'{e:.0f}' for e in r['evals'])} |")
    os.makedirs(os.path.dirname(args.out) or ".", exist_ok=True)
    with open(args.out, "w") as f:
        json.dump(rows, f, indent=2)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
