"""Evaluation on the true reward, with the traces behind the paper's Figures 4 and 5b.

Example:
    >>> import gymnasium as gym
    >>> from agents.pebble import SACTrue
    >>> agent = SACTrue(gym.make("Pendulum-v1"))
    >>> res = evaluate(agent, gym.make("Pendulum-v1"), episodes=1, seed=0)
    >>> round(res.summary()["eval/length"])
    200
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np
import torch

__all__ = ["EvalResult", "evaluate", "discounted_returns"]


def discounted_returns(rewards: np.ndarray, gamma: float) -> np.ndarray:
    """Discounted return-to-go ``G_t = sum_k gamma^k r_{t+k}`` of one episode, ``(T,) -> (T,)``."""
    out = np.zeros(len(rewards), np.float64)
    g = 0.0
    for t in range(len(rewards) - 1, -1, -1):
        g = rewards[t] + gamma * g
        out[t] = g
    return out


@dataclass
class EvalResult:
    """Per-episode results and per-step traces of :func:`evaluate`.

    ``q_*`` arrays hold, for the evaluated states whose discounted return is fully observed
    (the episode terminated, or at least ``horizon`` steps remained before truncation), the
    critic's ``Q_theta(s, pi(s))`` and the discounted returns obtained from ``s`` under the true
    and the learned reward.
    """

    returns_true: list[float] = field(default_factory=list)
    returns_learned: list[float] = field(default_factory=list)
    lengths: list[int] = field(default_factory=list)
    successes: list[float] = field(default_factory=list)
    rewards_true: list[np.ndarray] = field(default_factory=list)
    rewards_learned: list[np.ndarray] = field(default_factory=list)
    q_estimate: np.ndarray = field(default_factory=lambda: np.zeros(0))
    q_true_discounted: np.ndarray = field(default_factory=lambda: np.zeros(0))
    q_learned_discounted: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def summary(self) -> dict[str, float]:
        """Means (and std of the true return) as ``eval/...`` keys."""
        out = {
            "eval/return_true": float(np.mean(self.returns_true)),
            "eval/return_true_std": float(np.std(self.returns_true)),
            "eval/length": float(np.mean(self.lengths)),
        }
        if self.returns_learned and not any(map(math.isnan, self.returns_learned)):
            out["eval/return_learned"] = float(np.mean(self.returns_learned))
        if self.successes:
            out["eval/success_rate"] = float(np.mean(self.successes))
        if self.q_estimate.size:
            out["q/estimate"] = float(self.q_estimate.mean())
            out["q/true_discounted"] = float(self.q_true_discounted.mean())
            if not np.isnan(self.q_learned_discounted).any():
                ref = float(self.q_learned_discounted.mean())
                out["q/learned_discounted"] = ref
                out["q/overestimation_pct"] = (
                    100.0 * (out["q/estimate"] - ref) / max(abs(ref), 1e-8)
                )
        return out


def evaluate(
    agent: Any,
    env: gym.Env,
    episodes: int = 5,
    seed: int = 10_000,
    reward_model: Any = None,
    max_q_states: int = 10_000,
    max_episode_steps: int = 10_000,
) -> EvalResult:
    """Run deterministic episodes on ``env`` (the true reward) and collect traces.

    Args:
        agent: An agent with ``predict``; the Q diagnostics also need ``device`` and
            ``backbone`` (``q_value``, ``policy_action``, ``cfg.gamma``).
        env: A plain env (not a PreferenceEnv, so no labels or segments are consumed).
        episodes: Episodes to run; episode ``i`` is reset with ``seed + i``.
        seed: Base reset seed.
        reward_model: Learned reward to score the visited steps with (``predict(obs, act)``);
            default: the agent's PreferenceEnv model if it has one.
        max_q_states: At most this many states feed the Q diagnostics.
        max_episode_steps: Episodes are cut (as truncated) after this many steps, for envs
            without a time limit.
    """
    if reward_model is None and getattr(agent, "pref_env", None) is not None:
        reward_model = agent.pref_env.reward_model
    backbone = getattr(agent, "backbone", None)  # Q diagnostics need an actor-critic
    gamma = backbone.cfg.gamma if backbone is not None else 0.99
    horizon = int(math.ceil(math.log(0.01) / math.log(gamma))) if gamma < 1 else 10**9
    res = EvalResult()
    q_obs, q_true, q_learned = [], [], []
    for ep in range(episodes):
        obs, _ = env.reset(seed=seed + ep)
        done, terminated = False, False
        o_list, a_list, r_list, success = [], [], [], None
        while not done:
            act = agent.predict(obs, deterministic=True)
            o_list.append(obs)
            obs, r, terminated, truncated, info = env.step(act)
            a_list.append(act)
            r_list.append(float(r))
            if "success" in info:
                success = max(float(info["success"]), success or 0.0)
            done = terminated or truncated or len(r_list) >= max_episode_steps
        obs_arr, act_arr, r_true = np.stack(o_list), np.stack(a_list), np.asarray(r_list)
        if reward_model is not None:
            r_learned = np.asarray(reward_model.predict(obs_arr, act_arr), np.float64)
        else:
            r_learned = np.full(len(r_true), np.nan)
        res.returns_true.append(float(r_true.sum()))
        res.returns_learned.append(float(r_learned.sum()))
        res.lengths.append(len(r_true))
        res.rewards_true.append(r_true)
        res.rewards_learned.append(r_learned)
        if success is not None:
            res.successes.append(success)
        # states whose discounted return is observed to within 1% (gamma^horizon); episodes
        # shorter than the horizon fall back to their first half (truncated reference)
        keep = len(r_true) if terminated else max(0, len(r_true) - horizon)
        if keep == 0:
            keep = len(r_true) // 2
        q_obs.append(obs_arr[:keep])
        q_true.append(discounted_returns(r_true, gamma)[:keep])
        q_learned.append(discounted_returns(r_learned, gamma)[:keep])
    all_obs = np.concatenate(q_obs)
    if len(all_obs) and backbone is not None:
        rng = np.random.default_rng(seed)
        idx = rng.permutation(len(all_obs))[:max_q_states]
        dev = agent.device
        o_t = torch.as_tensor(all_obs[idx], dtype=torch.float32, device=dev)
        o_t = o_t.reshape(len(idx), -1)
        with torch.no_grad():
            q = backbone.q_value(o_t, backbone.policy_action(o_t))
        # agents that rescale the learned reward report Q in the learned reward's units
        scale = float(getattr(agent, "reward_scale", 1.0))
        res.q_estimate = q.cpu().numpy().astype(np.float64) / scale
        res.q_true_discounted = np.concatenate(q_true)[idx]
        res.q_learned_discounted = np.concatenate(q_learned)[idx]
    return res
