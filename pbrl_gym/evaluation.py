"""Held-out checks of a learned reward against the env's true reward."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

from pbrl_gym.reward_model import RewardModel

__all__ = ["Rollouts", "collect_rollouts", "reward_agreement", "LinearBehaviour"]


@dataclass(frozen=True)
class Rollouts:
    """Transitions of whole episodes.

    Attributes:
        obs: ``(N, *obs_shape)`` observations before each action.
        act: ``(N, *act_shape)`` actions.
        true_rewards: ``(N,)`` env rewards.
        episode: ``(N,)`` episode index of each transition.
    """

    obs: np.ndarray
    act: np.ndarray
    true_rewards: np.ndarray
    episode: np.ndarray


class LinearBehaviour:
    """Diverse behaviour for data collection: each episode uses a new random linear policy.

    ``a = clip(tanh(W obs + b) + noise)`` (rescaled to the action bounds), with ``W, b``
    redrawn at every :meth:`new_episode`.
    Gives far more varied returns than uniform random actions on locomotion tasks.

    Args:
        env: The env whose spaces are used (Box actions; other action spaces sample uniformly).
        rng: Random generator.
    """

    def __init__(self, env: gym.Env, rng: np.random.Generator) -> None:
        self.env = env
        self.rng = rng
        self.new_episode()

    def new_episode(self) -> None:
        space = self.env.action_space
        if isinstance(space, gym.spaces.Box):
            obs_dim = int(gym.spaces.flatdim(self.env.observation_space))
            self.w = self.rng.normal(0, 1.0 / np.sqrt(obs_dim), (space.shape[0], obs_dim))
            self.b = self.rng.normal(0, 0.5, space.shape[0])
            self.noise = self.rng.uniform(0.0, 0.5)

    def __call__(self, obs: Any) -> Any:
        space = self.env.action_space
        if not isinstance(space, gym.spaces.Box):
            return space.sample()
        x = np.asarray(gym.spaces.flatten(self.env.observation_space, obs), dtype=np.float64)
        a = np.tanh(self.w @ x + self.b) + self.noise * self.rng.normal(size=space.shape)
        low, high = space.low, space.high
        return np.clip(low + (a + 1) * 0.5 * (high - low), low, high).astype(space.dtype)


def collect_rollouts(
    env: gym.Env,
    episodes: int,
    seed: int,
    max_steps: int | None = None,
    policy: Callable[[Any], Any] | None = None,
) -> Rollouts:
    """Run ``episodes`` episodes and keep every transition.

    Actions come from ``policy(obs)`` when given (e.g. a trained agent's ``predict``), else from
    :class:`LinearBehaviour`, with a new random linear policy each episode.
    """
    rng = np.random.default_rng(seed)
    env.action_space.seed(seed)
    behaviour = LinearBehaviour(env, rng) if policy is None else None
    act_of = policy if policy is not None else behaviour
    obs_l, act_l, rew_l, ep_l = [], [], [], []
    for ep in range(episodes):
        if behaviour is not None:
            behaviour.new_episode()
        obs, _ = env.reset(seed=seed + ep)
        done, t = False, 0
        while not done and (max_steps is None or t < max_steps):
            act = act_of(obs)
            nxt, reward, terminated, truncated, info = env.step(act)
            obs_l.append(obs)
            act_l.append(act)
            rew_l.append(info.get("true_reward", reward))  # a PreferenceEnv keeps it in info
            ep_l.append(ep)
            obs, done, t = nxt, terminated or truncated, t + 1
    return Rollouts(
        obs=np.asarray(obs_l),
        act=np.asarray(act_l),
        true_rewards=np.asarray(rew_l, dtype=np.float64),
        episode=np.asarray(ep_l),
    )


def reward_agreement(
    model: RewardModel, data: Rollouts, segment_length: int, pairs: int, seed: int
) -> dict[str, float]:
    """Pearson correlation of learned vs true per-step reward, and preference accuracy.

    Preference accuracy: on ``pairs`` random pairs of in-episode segments, the fraction where the
    learned return difference has the sign of the true return difference (ties excluded).
    """
    learned = model.predict(data.obs, data.act).astype(np.float64)
    true = data.true_rewards
    pearson = float(np.corrcoef(learned, true)[0, 1])
    rng = np.random.default_rng(seed)
    t = segment_length
    n = len(true)
    starts = np.flatnonzero(
        (np.arange(n) + t <= n)
        & (data.episode[np.minimum(np.arange(n) + t - 1, n - 1)] == data.episode)
    )
    if len(starts) == 0:
        return {"pearson": pearson, "preference_accuracy": float("nan")}
    a, b = rng.choice(starts, pairs), rng.choice(starts, pairs)
    win = np.arange(t)
    dl = learned[a[:, None] + win].sum(1) - learned[b[:, None] + win].sum(1)
    dt = true[a[:, None] + win].sum(1) - true[b[:, None] + win].sum(1)
    decided = dt != 0
    acc = float(np.mean(np.sign(dl[decided]) == np.sign(dt[decided])))
    return {"pearson": pearson, "preference_accuracy": acc}
