"""Train Stable-Baselines3 SAC from scripted preferences instead of the env's reward.

    python examples/sb3_sac_preferences.py --steps 20000

The PreferenceEnv labels 10 pairs every 1000 steps (up to 100) and retrains the reward model;
RelabelCallback rewrites the replay buffer's rewards after each update. The final evaluation
uses the env's true reward.
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np
from stable_baselines3 import SAC

from pbrl_gym import PreferenceEnv, ScriptedTeacher
from pbrl_gym.integrations.sb3 import RelabelCallback


def main(argv: list[str] | None = None) -> float:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--env", default="Pendulum-v1")
    parser.add_argument("--steps", type=int, default=20000)
    parser.add_argument("--feedback-every", type=int, default=1000)
    parser.add_argument("--labels", type=int, default=100)
    parser.add_argument("--eval-episodes", type=int, default=5)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    env = PreferenceEnv(
        gym.make(args.env),
        segment_length=25,
        teacher=ScriptedTeacher(seed=args.seed),
        feedback_every=args.feedback_every,
        queries_per_feedback=10,
        max_feedback=args.labels,
        seed=args.seed,
    )
    model = SAC("MlpPolicy", env, learning_starts=min(1000, args.steps // 2), seed=args.seed)
    model.learn(args.steps, callback=RelabelCallback(env))
    returns = []
    for ep in range(args.eval_episodes):
        obs, _ = env.reset(seed=10_000 + ep)
        done, total = False, 0.0
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, _, term, trunc, info = env.step(action)
            total += info["true_reward"]
            done = term or trunc
        returns.append(total)
    mean = float(np.mean(returns))
    print(
        f"labels used: {env.num_feedback}; true return over {args.eval_episodes} episodes: "
        f"{mean:.1f} +- {np.std(returns):.1f}"
    )
    return mean


if __name__ == "__main__":
    main()
