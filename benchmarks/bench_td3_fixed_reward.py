"""TD3 on a fixed learned reward: the reward model a finished run ended with, from step 1.

STAR-TD3 on cheetah-run ends far below ``td3-true``, and what differs between the two runs is
the reward: STAR's is learned online (pre-training, then 10 rounds of labels and refits). This
runs ``pbrl-gym train`` with TD3 on the *final* reward model of a finished run (``--reward-from
RUN/checkpoint.pt``), loaded before the first update and never trained again: no pre-training,
no feedback, ``td3-true``'s schedule otherwise (1000 random steps, then updates every step). The
stored rewards are the model's, scaled to std 1 over the replay buffer (as STAR scales them) at
step 1000 and every 5000 steps after. The true reward is logged as in every run.

If TD3 gets as far on this reward as on the true one, the final reward is good enough and what
holds STAR back is how it gets there; if not, the learned reward itself is the limit.

``--fit-pairs N`` instead fits a fresh reward model (the library's defaults) offline on N pairs
of 50-step segments drawn uniformly from the whole replay buffer of the ``--reward-from`` run,
labelled by the true reward, in rounds of ``--fit-round`` pairs (the model retrained on all
pairs so far after each): the reward more, and more evenly spread, labels would give.

Pass ``--algo star-no-both`` (TD3, no conservative critic) or ``--algo star`` (with it) and any
other ``pbrl-gym train`` flags; ``--feedback 0 --pretrain-steps 0`` are added.

Usage: python -m benchmarks.bench_td3_fixed_reward --reward-from RUN/checkpoint.pt \\
    --env dm_control/cheetah-run-v0 --algo star-no-both --steps 100000 --seed 5 --out DIR \\
    --no-progress --threads 1
"""

from __future__ import annotations

import argparse
import sys

import agents
import agents.base as base
from benchmarks.bench_reward_inputs import fit
from pbrl_gym.cli import main
from pbrl_gym.reward_model import RewardModelConfig

RESCALE_EVERY = 5000


def patch(reward_state: dict) -> None:
    """Make every learned-reward agent load ``reward_state`` at ``learn_start`` and never learn."""

    def fixed_reward(self: base.OffPolicyAgent, t: int, log: base.Logger) -> None:
        start = self.cfg.learn_start
        if t < start:
            return
        if not self.reward_learning_started:
            self.reward_learning_started = True
            self.pref_env.reward_model.load_state_dict(reward_state)
            self.relabel()  # the random steps were stored with the untrained model's reward
            print(f"step {t}: fixed reward loaded, scale {self.reward_scale:.3f}", flush=True)
        elif (t - start) % RESCALE_EVERY == 0:
            self.rescale_reward()
            print(f"step {t}: scale {self.reward_scale:.3f}", flush=True)
        else:
            return
        log("feedback", t, {"reward_scale": float(self.reward_scale)})

    base.OffPolicyAgent._maybe_feedback = fixed_reward


def reward_state(path: str, fit_pairs: int, per_round: int, seed: int) -> dict:
    """The state of the reward model in the ``pbrl-gym train`` checkpoint ``path``; with
    ``fit_pairs > 0`` instead that of a fresh model after :func:`fit` on ``fit_pairs`` uniform
    pairs of the checkpoint's replay buffer (rounds of ``per_round`` pairs, each drawn from the
    whole buffer)."""
    agent = agents.load(path)
    if fit_pairs <= 0:
        return agent.pref_env.reward_model.state_dict()
    steps = agent.replay.size
    rounds = [(steps, min(per_round, fit_pairs - k)) for k in range(0, fit_pairs, per_round)]
    model = fit(agent, RewardModelConfig(), seed, rounds=rounds)
    print(f"fitted on {fit_pairs} uniform pairs of {path} ({steps} steps)", flush=True)
    return model.state_dict()


if __name__ == "__main__":
    p = argparse.ArgumentParser(add_help=False)
    p.add_argument("--reward-from", required=True)
    p.add_argument("--fit-pairs", type=int, default=0)
    p.add_argument("--fit-round", type=int, default=100)
    p.add_argument("--seed", type=int, default=0)
    args, rest = p.parse_known_args()
    patch(reward_state(args.reward_from, args.fit_pairs, args.fit_round, args.seed))
    rest = [*rest, "--seed", str(args.seed)]
    sys.exit(main(["train", *rest, "--feedback", "0", "--pretrain-steps", "0"]))
