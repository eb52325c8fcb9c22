"""Does an average of the policy's recent weights fall over less than the final policy?

On cheetah-run most of the spread between seeds arises after the labels run out (step 55k at
100k steps, the reward fixed from then on), and it is how often each final policy falls over.
The policy's quality swings between neighbouring evaluations. This script takes runs trained
with ``pbrl-gym train --snapshot-every N`` (the actor's weights saved every ``N`` steps; the
training is step for step the run without it) and evaluates, on the same new deterministic
episodes, the final actor, TD3's target actor (a Polyak average with ``tau``) and uniform
averages of the snapshots of the last ``W`` steps (stochastic weight averaging read
post hoc), for each ``W`` of ``--windows``, and, with ``--singles``, the snapshots of the listed
steps each on its own (how much the policy's quality moves between neighbouring snapshots).

Per run and policy it prints the mean true return over ``--episodes`` episodes and the share
of them in which the cheetah falls (``bench_final_eval.upside_down_share``); then, over runs,
each policy's mean and its paired difference with the final actor (exact one-sided sign-flip
p, ``benchmarks/paired.py``). Saves everything to ``--out`` (JSON).

Usage:
    python -m benchmarks.bench_policy_average RUN_DIR... --windows 10000,20000,45000 \\
        --episodes 50 --out benchmarks/results/policy_average.json
"""

from __future__ import annotations

import argparse
import copy
import json
from pathlib import Path

import numpy as np
import torch

import agents
from agents.common.envs import make_base_env
from benchmarks.bench_final_eval import policy_returns, upside_down_share
from benchmarks.paired import paired_summary

__all__ = ["average_snapshots", "main"]


def average_snapshots(files: list[Path]) -> dict[str, torch.Tensor]:
    """Parameter-wise mean of the ``actor`` state dicts saved in ``files``."""
    states = [torch.load(f)["actor"] for f in files]
    return {k: torch.stack([s[k].float() for s in states]).mean(0) for k in states[0]}


def _policies(
    run: Path, agent, windows: list[int], singles: list[int]
) -> dict[str, dict[str, torch.Tensor]]:
    """The weights to score, by name, for ``agent`` loaded from ``run``'s final checkpoint."""
    steps = agent.num_steps
    found = sorted((run / "snapshots").glob("actor_*.pt"))
    by_step = {int(f.stem.split("_")[1]): f for f in found}
    if steps not in by_step:
        raise SystemExit(f"{run}: expected snapshots/actor_{steps:07d}.pt (the final step); "
                         f"found {len(found)} snapshots")  # fmt: skip
    nets = agent.backbone.nets
    # copies: the agent's actor is overwritten with each policy in turn
    out = {"final": copy.deepcopy(nets.actor.state_dict())}
    if hasattr(nets, "actor_target"):
        out["target"] = copy.deepcopy(nets.actor_target.state_dict())
    for w in windows:
        files = [f for s, f in sorted(by_step.items()) if steps - w < s <= steps]
        out[f"avg{w}"] = average_snapshots(files)
    for step in singles:
        if step not in by_step:
            raise SystemExit(
                f"{run}: --singles asks for step {step}; no snapshots/actor_{step:07d}.pt"
            )
        out[f"step{step}"] = torch.load(by_step[step])["actor"]
    return out


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("runs", nargs="+", help="run folders with checkpoint.pt and snapshots/")
    p.add_argument("--windows", default="10000,20000,45000",
                   help="comma-separated averaging windows in steps")  # fmt: skip
    p.add_argument("--singles", default="", help="comma-separated snapshot steps, each alone")
    p.add_argument("--episodes", type=int, default=50)
    p.add_argument("--seed", type=int, default=200_000, help="first reset seed of the episodes")
    p.add_argument("--fall-share", type=float, default=0.25)
    p.add_argument("--out", default=None, help="JSON file for all figures")
    args = p.parse_args(argv)
    windows = [int(w) for w in args.windows.split(",") if w]
    singles = [int(w) for w in args.singles.split(",") if w]
    if any(w < 1 for w in windows):
        p.error(f"--windows expects positive step counts; got {args.windows!r}")
    missing = [r for r in args.runs if not (Path(r) / "snapshots").is_dir()]
    if missing:
        p.error(f"expected run folders written with --snapshot-every; no snapshots/ in {missing}")
    torch.set_num_threads(1)
    results: dict[str, dict[str, dict]] = {}
    for run in map(Path, args.runs):
        agent = agents.load(str(run / "checkpoint.pt"))
        env = make_base_env(json.loads((run / "config.json").read_text())["spec"]["env"])
        results[run.name] = {}
        for name, state in _policies(run, agent, windows, singles).items():
            agent.backbone.nets.actor.load_state_dict(state)
            ret, rollouts = policy_returns(agent, env, args.episodes, args.seed)
            fell = upside_down_share(rollouts.obs, rollouts.episode) > args.fall_share
            r = results[run.name][name] = {
                "mean": float(ret.mean()), "falls": float(fell.mean()), "returns": ret.tolist()
            }  # fmt: skip
            print(f"{run.name:20s} {name:9s} {r['mean']:7.1f}  falls {r['falls']:.2f}", flush=True)
        env.close()
    names = list(next(iter(results.values())))
    final = {i: results[run]["final"]["mean"] for i, run in enumerate(results)}
    summary = {}
    for name in names:
        by_run = {i: results[run][name]["mean"] for i, run in enumerate(results)}
        falls = np.mean([results[run][name]["falls"] for run in results])
        summary[name] = {"mean": float(np.mean(list(by_run.values()))), "falls": float(falls)}
        line = f"{name:9s} mean {summary[name]['mean']:7.1f}  falls {falls:.2f}"
        if name != "final" and len(results) > 1:
            d = summary[name]["minus_final"] = paired_summary(by_run, final)
            line += (f"  - final: {d['mean']:+.1f} (ahead on {d['ahead']} of {len(results)}, "
                     f"SE {d['se']:.1f}, p {d['p']:.4f})")  # fmt: skip
        print(line)
    if args.out:
        report = {"episodes": args.episodes, "seed": args.seed, "summary": summary,
                  "runs": results}  # fmt: skip
        Path(args.out).write_text(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
