"""The state every preference-learning agent's loop keeps, shared by the continuous and the
discrete agents: the env and its :class:`pbrl_gym.PreferenceEnv`, the feedback schedule, the
counters, the state-entropy reward, the random generator and the parts of a checkpoint that
hold them.

An agent class inherits :class:`LoopState`, calls :meth:`LoopState._setup` first in its
``__init__`` and :meth:`LoopState._start_loop` last, and adds :meth:`LoopState._loop_state` to
its :meth:`state_dict` (restored by :meth:`LoopState._load_loop_state`).
"""

from __future__ import annotations

import os
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from agents.common.checkpoint import FORMAT, env_spaces, save_atomic
from agents.common.entropy import StateEntropyReward
from agents.common.episodes import EpisodeStats
from agents.common.feedback import FeedbackSchedule
from pbrl_gym._api import find_preference_env
from pbrl_gym.errors import ConfigError

__all__ = ["LoopState"]


class LoopState:
    """Mixin of the agents' shared loop state (see the module docstring)."""

    cfg: Any

    def _setup(
        self,
        env: gym.Env,
        config: Any,
        seed: int,
        device: str | torch.device,
        env_spec: dict[str, Any] | None,
    ) -> None:
        """Keep the arguments; ``config=None`` takes :meth:`default_config`."""
        self.cfg = config or self.default_config()  # type: ignore[attr-defined]
        self.seed, self.device, self.env_spec = int(seed), torch.device(device), env_spec
        self.env = env

    def _find_preference_env(self) -> None:
        """Find the env's :class:`pbrl_gym.PreferenceEnv`; a learned-reward agent needs one."""
        self.pref_env = find_preference_env(self.env)
        if self.cfg.learned_reward and self.pref_env is None:
            raise ConfigError(
                f"{type(self).__name__} learns from preferences: expected a "
                "pbrl_gym.PreferenceEnv (with a teacher), got "
                f"{type(self.env).__name__}. Wrap the env or use learned_reward=False."
            )

    def _start_loop(self) -> None:
        """Counters, schedule, entropy reward and generator of a fresh run; a learned-reward
        agent relabels its memory at every reward update (``relabel``)."""
        self.entropy = StateEntropyReward(self.cfg.knn_k)
        self.rng = np.random.default_rng(self.seed)
        self.reward_scale = 1.0
        """Factor between the reward model's output and the stored rewards
        (``cfg.normalize_reward``)."""
        self.num_steps = 0
        self.num_episodes = 0
        self.schedule = FeedbackSchedule(self.cfg.learn_start, self.cfg.feedback_every)
        self._obs: Any = None
        self._reset_seed: int | None = self.seed
        self.stats = EpisodeStats()
        if self.cfg.learned_reward:
            self.pref_env.on_reward_update(lambda info: self.relabel())  # type: ignore[attr-defined]

    @property
    def reward_learning_started(self) -> bool:
        """True once the first feedback round was due (the end of pre-training)."""
        return self.schedule.started

    def _loop_state(self) -> dict[str, Any]:
        """The checkpoint entries of this state (the agent adds its networks and memory)."""
        return {
            "algo": type(self).algo,  # type: ignore[attr-defined]
            "format": FORMAT,
            "config": self.cfg.to_dict(),
            "seed": self.seed,
            "env_spec": self.env_spec,
            "env_spaces": env_spaces(self.env),  # checked when restored into an env
            "entropy_rms": self.entropy.rms.state_dict(),
            "rng": self.rng.bit_generator.state,
            "num_steps": self.num_steps,
            "num_episodes": self.num_episodes,
            "reward_learning_started": self.reward_learning_started,
            "reward_trained": self.schedule.trained,
            "reward_scale": self.reward_scale,
            "preference": None if self.pref_env is None else self.pref_env.state_dict(),
        }

    def _load_loop_state(self, d: dict[str, Any]) -> None:
        """Restore :meth:`_loop_state`. An env cannot be checkpointed mid-episode: a resumed run
        starts a new episode, seeded from the episode count so that resuming is reproducible."""
        self.entropy.rms.load_state_dict(d["entropy_rms"])
        self.rng.bit_generator.state = d["rng"]
        self.num_steps, self.num_episodes = int(d["num_steps"]), int(d["num_episodes"])
        self.schedule.started = bool(d["reward_learning_started"])
        # (a checkpoint written before this entry existed ran the warm-up at its first round)
        self.schedule.trained = bool(d.get("reward_trained", self.schedule.started))
        self.reward_scale = float(d["reward_scale"])
        if self.pref_env is not None and d["preference"] is not None:
            self.pref_env.load_state_dict(d["preference"])
        self._obs = None
        self._reset_seed = self.seed + 1 + self.num_episodes

    def save(self, path: str | os.PathLike[str]) -> None:
        """Write the checkpoint to ``path`` (``torch.save``); reload with ``agents.load``."""
        save_atomic(self.state_dict(), path)  # type: ignore[attr-defined]
