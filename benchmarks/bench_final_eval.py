"""How much of a run's final true return is the evaluation's luck: finished checkpoints
re-evaluated on many more episodes.

``pbrl-gym train`` ends with a 5-episode deterministic evaluation (reset seeds ``10_000 +
steps`` and on). This script loads each run's ``checkpoint.pt``, replays that evaluation and
reports its return next to the run's ``eval.json`` figure (the same reset seeds should give the
same return; the two are printed side by side, not compared), then runs
``--episodes`` more deterministic episodes from reset seeds ``--seed`` and on, and prints per run:
the run's own 5-episode figure, the mean and std of the new episodes' true returns, their range,
and the std that a 5-episode mean of them has (the evaluation noise of the run's figure).

On dm_control cheetah ids it also counts the episodes in which the cheetah falls over: the share
of an episode's steps with the torso upside down (the root's pitch, observation entry 1 of the
flattened ``position``, more than 90 degrees from upright), an episode counting as a fall when
that share exceeds ``--fall-share``, and the mean return of the episodes without a fall.

With ``--pair A,B`` (two algorithm names, run folders named ``ALGO-sSEED``) it adds the paired
differences A - B over the seeds both have, on the 5-episode figures and on the new means, with
the exact one-sided sign-flip p that A leads (``benchmarks/paired.py``).
Saves everything to ``--out`` (JSON).

Usage:
    python -m benchmarks.bench_final_eval RUN_DIR... --episodes 50 --pair noise0.2,pebble \\
        --out benchmarks/results/final_eval.json
"""

from __future__ import annotations

import argparse
import json
import re
from functools import partial
from pathlib import Path

import numpy as np
import torch

import agents
from agents.common.envs import make_base_env
from benchmarks.paired import paired_summary
from pbrl_gym.evaluation import collect_rollouts

__all__ = ["evaluate_run", "main", "policy_returns", "upside_down_share"]

PITCH_INDEX = 1
"""Root pitch (``rooty``) in dm_control cheetah's flattened observation: ``position`` comes
first (Dict keys are sorted) and holds ``qpos[1:]`` = (rootz, rooty, bthigh, ...)."""


def upside_down_share(obs: np.ndarray, episode: np.ndarray) -> np.ndarray:
    """Per episode, the share of steps whose root pitch is more than 90 degrees from upright
    (the pitch is an unbounded hinge angle, so it is wrapped to (-pi, pi] first)."""
    pitch = np.angle(np.exp(1j * obs[:, PITCH_INDEX].astype(np.float64)))
    down = np.abs(pitch) > np.pi / 2
    return np.bincount(episode, down) / np.bincount(episode)


def policy_returns(agent, env, episodes: int, seed: int):
    """True returns ``(episodes,)`` of ``agent``'s deterministic policy from reset seeds ``seed``
    on, and the rollouts themselves."""
    r = collect_rollouts(env, episodes, seed, policy=partial(agent.predict, deterministic=True))
    return np.bincount(r.episode, r.true_rewards, minlength=episodes), r


def evaluate_run(run: Path, episodes: int, seed: int, fall_share: float) -> dict:
    """The figures of one run folder (see the module docstring)."""
    agent = agents.load(str(run / "checkpoint.pt"))
    own = json.loads((run / "eval.json").read_text())
    spec = json.loads((run / "config.json").read_text())["spec"]
    env_id = spec["env"]
    env = make_base_env(env_id)
    # the run's own final evaluation: 5 episodes (TrainSpec.eval_episodes) from 10_000 + steps
    n_own = int(spec.get("eval_episodes", 5))
    again, _ = policy_returns(agent, env, n_own, 10_000 + int(own["steps"]))
    new, rollouts = policy_returns(agent, env, episodes, seed)
    env.close()
    out = {
        "env": env_id,
        "own_5": float(own["eval/return_true"]),
        "own_reproduced": float(again.mean()),
        "returns": new.tolist(),
        "mean": float(new.mean()),
        "std": float(new.std(ddof=1)),
        "se_of_5_episode_mean": float(new.std(ddof=1) / np.sqrt(n_own)),
    }
    if "cheetah" in env_id:
        share = upside_down_share(rollouts.obs, rollouts.episode)
        fell = share > fall_share
        out.update(
            upside_down=share.tolist(),
            falls=float(fell.mean()),
            mean_without_fall=float(new[~fell].mean()) if (~fell).any() else float("nan"),
            mean_with_fall=float(new[fell].mean()) if fell.any() else float("nan"),
        )
    return out


def _paired(results: dict[str, dict], a: str, b: str) -> dict:
    def by_seed(algo: str) -> dict[int, dict]:
        found = {}
        for name, r in results.items():
            m = re.fullmatch(rf"{re.escape(algo)}-s(\d+)", name)
            if m:
                found[int(m.group(1))] = r
        return found

    ra, rb = by_seed(a), by_seed(b)
    out: dict = {"seeds": sorted(set(ra) & set(rb))}
    for key in ("own_5", "mean"):
        out[key] = paired_summary({s: r[key] for s, r in ra.items()},
                                  {s: r[key] for s, r in rb.items()})  # fmt: skip
    return out


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("runs", nargs="+", help="run folders holding checkpoint.pt and eval.json")
    p.add_argument("--episodes", type=int, default=50)
    p.add_argument("--seed", type=int, default=200_000, help="first reset seed of the new episodes")
    p.add_argument("--fall-share", type=float, default=0.25,
                   help="an episode falls when this share of its steps is upside down")  # fmt: skip
    p.add_argument("--pair", default=None, help="A,B: paired differences A - B by seed")
    p.add_argument("--out", default=None, help="JSON file for all figures")
    args = p.parse_args(argv)
    if args.episodes < 2:
        p.error(f"--episodes expects at least 2 (a std is reported); got {args.episodes}")
    missing = [r for r in args.runs if not (Path(r) / "checkpoint.pt").exists()]
    if missing:
        p.error(f"expected run folders with checkpoint.pt; missing in {missing}")
    torch.set_num_threads(1)
    results: dict[str, dict] = {}
    for run in map(Path, args.runs):
        r = results[run.name] = evaluate_run(run, args.episodes, args.seed, args.fall_share)
        falls = f" falls {r['falls']:.2f}, without a fall {r['mean_without_fall']:.1f}" \
            if "falls" in r else ""  # fmt: skip
        print(f"{run.name:20s} own 5 {r['own_5']:7.1f} (reproduced {r['own_reproduced']:7.1f}) | "
              f"{args.episodes} new: {r['mean']:7.1f} +- {r['std']:5.1f} "
              f"[{min(r['returns']):.0f}, {max(r['returns']):.0f}], "
              f"5-episode SE {r['se_of_5_episode_mean']:5.1f}{falls}", flush=True)  # fmt: skip
    report: dict = {"episodes": args.episodes, "seed": args.seed, "runs": results}
    if args.pair:
        a, _, b = args.pair.partition(",")
        report["paired"] = pr = _paired(results, a, b)
        for key in ("own_5", "mean"):
            q = pr[key]
            print(f"{a} - {b}, {key}, seeds {pr['seeds']}: {q['mean']:+.1f} "
                  f"(ahead on {q['ahead']} of {len(pr['seeds'])}, SE {q['se']:.1f}, "
                  f"sign-flip p {q['p']:.4f})")  # fmt: skip
    if args.out:
        Path(args.out).write_text(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
