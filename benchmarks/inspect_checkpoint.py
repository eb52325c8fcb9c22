"""What a continuous-control checkpoint's policy and learned reward look like.

For ``pbrl-gym train`` checkpoints of learned-reward agents (STAR, PEBBLE): how often the
deterministic policy sits near the action bounds, whether the learned reward depends on the
action (the policy's, the replayed and uniformly random actions on the same states), and how
well the learned reward tracks the true one over the replay buffer and over its latest steps.

Usage:
    python benchmarks/inspect_checkpoint.py runs/star/checkpoint.pt
"""

from __future__ import annotations

import argparse
import json

import numpy as np
import torch

import agents

__all__ = ["inspect", "main"]


def inspect(path: str, states: int = 3000, recent: int = 5000, seed: int = 0) -> dict[str, float]:
    """Figures of one checkpoint (see the module docstring)."""
    agent = agents.load(path)
    rep, n = agent.replay, agent.replay.size
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, n, states)
    obs, act = rep.obs[idx], rep.act[idx]
    with torch.no_grad():
        pi = agent.backbone.policy_action(torch.from_numpy(obs)).numpy()
    uniform = rng.uniform(-1.0, 1.0, act.shape).astype(np.float32)
    model = agent.pref_env.reward_model
    r = {k: model.predict(obs, agent.to_env_action(a)) for k, a in
         (("policy", pi), ("replay", act), ("uniform", uniform))}  # fmt: skip
    lo = max(0, n - recent)
    return {
        "steps": float(agent.num_steps),
        "labels": float(agent.pref_env.num_feedback),
        "policy_near_bound": float((np.abs(pi) > 0.9).mean()),
        "replay_near_bound": float((np.abs(rep.act[:n]) > 0.9).mean()),
        "r_hat_policy_actions": float(r["policy"].mean()),
        "r_hat_replay_actions": float(r["replay"].mean()),
        "r_hat_uniform_actions": float(r["uniform"].mean()),
        "corr_learned_true_replay": float(np.corrcoef(rep.reward[:n], rep.true_reward[:n])[0, 1]),
        "r_hat_recent_mean": float(rep.reward[lo:n].mean()),
        "r_hat_replay_mean": float(rep.reward[:n].mean()),
        "true_reward_recent_mean": float(rep.true_reward[lo:n].mean()),
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("checkpoints", nargs="+")
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    for path in args.checkpoints:
        print(json.dumps({"checkpoint": path, **{k: round(v, 4) for k, v in
                                                 inspect(path).items()}}))  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
