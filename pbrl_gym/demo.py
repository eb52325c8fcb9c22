"""``pbrl-gym demo``: learn a reward from scripted preferences on a MuJoCo task.

Wraps the env in :class:`~pbrl_gym.PreferenceEnv`, drives it with diverse random linear
behaviour, labels pairs with the rational :class:`~pbrl_gym.ScriptedTeacher` in rounds, trains
the reward ensemble after each round, and reports, on held-out episodes, the preference
accuracy and the Pearson correlation between learned and true reward.
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np

from pbrl_gym.env import PreferenceEnv
from pbrl_gym.errors import ConfigError
from pbrl_gym.evaluation import LinearBehaviour, collect_rollouts, reward_agreement
from pbrl_gym.teachers import ScriptedTeacher

__all__ = ["add_arguments", "run"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Declare the demo's options on ``parser``."""
    parser.add_argument("--env", default="Hopper-v5", help="Gymnasium env id")
    parser.add_argument("--labels", type=int, default=100, help="preference labels to collect")
    parser.add_argument("--rounds", type=int, default=10, help="feedback rounds")
    parser.add_argument("--steps-per-round", type=int, default=2000, help="env steps per round")
    parser.add_argument("--segment-length", type=int, default=25, help="steps per segment")
    parser.add_argument("--margin", type=float, default=0.05, help="PMR margin eps (0: plain BT)")
    parser.add_argument("--sampler", default="disagreement", help="query sampler")
    parser.add_argument(
        "--reward-updates", type=int, default=200, help="reward-model updates per round"
    )
    parser.add_argument("--seed", type=int, default=0, help="seed of everything")
    parser.add_argument("--store", default=None, help="SQLite file to keep the labels in")
    parser.add_argument(
        "--held-out-episodes", type=int, default=30, help="episodes the agreement is measured on"
    )


def run(args: argparse.Namespace) -> int:
    """Run the demo; prints the figures and returns 0.

    Raises:
        ConfigError: A count below 1 (``--labels``, ``--rounds``, ``--steps-per-round``,
            ``--held-out-episodes``).
    """
    for name in ("labels", "rounds", "steps_per_round", "held_out_episodes"):
        value = getattr(args, name)
        if value < 1:
            flag = "--" + name.replace("_", "-")
            raise ConfigError(f"pbrl-gym demo {flag}: expected >= 1; got {value}")
    t0 = time.perf_counter()
    env = PreferenceEnv(
        gym.make(args.env),
        segment_length=args.segment_length,
        margin=args.margin,
        sampler=args.sampler,
        teacher=ScriptedTeacher(seed=args.seed),
        max_feedback=args.labels,
        queries_per_feedback=max(1, args.labels // args.rounds),
        reward_updates=args.reward_updates,
        store=args.store,
        seed=args.seed,
    )
    rng = np.random.default_rng(args.seed)
    behaviour = LinearBehaviour(env, rng)
    obs, _ = env.reset(seed=args.seed)
    episode = 0
    info: dict[str, float] | None = None
    print(f"pbrl-gym demo: {args.env}, {args.labels} labels in {args.rounds} rounds")
    for r in range(args.rounds):
        for _ in range(args.steps_per_round):
            obs, _, terminated, truncated, _ = env.step(behaviour(obs))
            if terminated or truncated:
                episode += 1
                behaviour.new_episode()
                obs, _ = env.reset(seed=args.seed + episode)
        info = env.request_feedback() or info
        if info:
            print(
                f"  round {r + 1:2d}: labels={env.num_feedback:4d} "
                f"train_loss={info['loss']:.3f} train_acc={info['accuracy']:.3f}"
            )
    held_out = collect_rollouts(
        gym.make(args.env), episodes=args.held_out_episodes, seed=10_000 + args.seed
    )
    eval_len = min(args.segment_length, 10)
    figures = reward_agreement(env.reward_model, held_out, eval_len, pairs=2000, seed=args.seed)
    print(
        f"held-out ({len(held_out.true_rewards)} transitions of {args.held_out_episodes} new "
        f"episodes, {eval_len}-step segment pairs): "
        f"preference accuracy={figures['preference_accuracy']:.3f} "
        f"pearson(learned, true)={figures['pearson']:.3f} "
        f"[{time.perf_counter() - t0:.0f} s]"
    )
    env.close()
    return 0
