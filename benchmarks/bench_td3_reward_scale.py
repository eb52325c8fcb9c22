"""TD3 on the true reward, rescaled as STAR rescales its learned reward.

STAR divides its learned rewards by their standard deviation over the replay buffer at every
relabelling (``AgentConfig.normalize_reward``), so its TD3 sees rewards of std 1, where
``td3-true`` on dm_control cheetah-run sees the true reward (std about 0.08 over its replay).
This runs ``pbrl-gym train --algo td3-true`` with the true reward divided by its replay std,
refreshed every 5000 steps from step 10000 on (the feedback schedule of a 100k-step run), to
tell whether that scale alone changes what TD3 learns. Any ``pbrl-gym train`` flags are passed
through; the rescaling is printed at each refresh.

Usage: python -m benchmarks.bench_td3_reward_scale --env dm_control/cheetah-run-v0 \\
    --algo td3-true --steps 100000 --seed 0 --out DIR --no-progress --threads 1
"""

from __future__ import annotations

import sys

import agents.base as base
from pbrl_gym.cli import main

START, EVERY = 10_000, 5000
_update = base.OffPolicyAgent._update


def _rescaled_update(self: base.OffPolicyAgent) -> None:
    t = self.num_steps
    if not self.cfg.learned_reward and t >= START and t % EVERY == 0:
        self.rescale_reward()
        std = 1.0 / self.reward_scale
        print(f"step {t}: true-reward std {std:.4f}, scale {self.reward_scale:.2f}", flush=True)
    _update(self)


if __name__ == "__main__":
    base.OffPolicyAgent._update = _rescaled_update
    sys.exit(main(["train", *sys.argv[1:]]))
