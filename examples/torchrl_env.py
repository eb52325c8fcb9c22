"""Run a PreferenceEnv under TorchRL: ``GymWrapper`` turns it into a TorchRL env.

    python examples/torchrl_env.py --steps 2000

TorchRL (the ``torchrl`` extra, ``pip install -e '.[torchrl]'``, torchrl 0.14.1 beside torch 2.13.0)
sees a plain Gymnasium env: ``rollout`` returns TensorDicts whose ``("next", "reward")`` is the
learned reward. The env's true reward is read from ``info`` into ``("next", "true_reward")``. A tiny
linear policy (a ``TensorDictModule``) drives Pendulum-v1. Meanwhile the wrapper's scripted teacher
labels 10 pairs every ``--feedback-every`` steps and the reward ensemble retrains. The script prints
the labels used and the correlation of learned and true reward over the last rollout.
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np
import torch
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.envs.libs.gym import GymWrapper, default_info_dict_reader

from pbrl_gym import PreferenceEnv, ScriptedTeacher


class TrueRewardReader(default_info_dict_reader):
    """Copies ``info["true_reward"]`` (a Python float; absent after a reset) as a float32."""

    def __init__(self) -> None:
        from torchrl.data import Unbounded

        super().__init__(["true_reward"], spec={"true_reward": Unbounded((), dtype=torch.float32)})

    def __call__(self, info: dict, tensordict):
        found = {k: np.float32(v) for k, v in info.items() if k == "true_reward"}
        return super().__call__(found, tensordict)


def main(argv: list[str] | None = None) -> float:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--steps", type=int, default=2000, help="env steps, in rollouts of 200")
    parser.add_argument("--feedback-every", type=int, default=200)
    parser.add_argument("--labels", type=int, default=100)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    torch.manual_seed(args.seed)
    pref_env = PreferenceEnv(
        gym.make("Pendulum-v1"),
        segment_length=25,
        teacher=ScriptedTeacher(seed=args.seed),
        feedback_every=args.feedback_every,
        queries_per_feedback=10,
        max_feedback=args.labels,
        seed=args.seed,
    )
    env = GymWrapper(pref_env)
    env.set_info_dict_reader(TrueRewardReader())
    env.set_seed(args.seed)
    policy = TensorDictModule(
        nn.Sequential(nn.Linear(3, 1), nn.Tanh()), in_keys=["observation"], out_keys=["action"]
    )
    policy.requires_grad_(False)
    # No torch.no_grad() around the rollout: the wrapper trains its reward model inside step().
    learned, true = np.zeros(0), np.zeros(0)
    for _ in range(max(1, args.steps // 200)):
        td = env.rollout(200, policy=policy)
        learned = td["next", "reward"].reshape(-1).numpy()
        true = td["next", "true_reward"].reshape(-1).numpy()
    corr = float(np.corrcoef(learned, true)[0, 1])
    print(
        f"labels used: {pref_env.num_feedback}; last rollout of {len(learned)} steps: "
        f"corr(learned, true reward) = {corr:.3f}"
    )
    env.close()
    return corr


if __name__ == "__main__":
    main()
