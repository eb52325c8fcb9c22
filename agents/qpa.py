"""QPA (Hu et al., ICLR 2024) on PEBBLE: query-policy alignment.

Two changes to PEBBLE, both about the current policy's own behaviour:

* policy-aligned queries: every feedback round draws both segments of each pair uniformly from
  the last ``QPAConfig.episodes`` episodes (about ``episodes x`` the episode length in steps),
  instead of the whole buffer by disagreement;
* hybrid experience replay: once reward learning starts, ``QPAConfig.recent_share`` of every
  replay batch comes from those same recent transitions, the rest uniformly from the whole
  buffer, so the critic also fits the learned reward where the policy now goes.

Settings from the QPA paper: a policy-aligned buffer of 10 episodes (its DMControl default; it
uses up to 60 on some tasks), half of each batch from it. QPA's third part, data augmentation
of the queried segments, is SURF's temporal cropping (``--crop-steps``); it is off here so the
two QPA changes are measured alone.

Example:
    >>> import gymnasium as gym
    >>> from pbrl_gym import PreferenceEnv, ScriptedTeacher
    >>> env = PreferenceEnv(gym.make("Pendulum-v1"), segment_length=10, teacher=ScriptedTeacher(),
    ...                     max_feedback=20, reward_updates=5, seed=0)
    >>> cfg = QPA.default_config().scaled(
    ...     (32,), 32, seed_steps=50, pretrain_steps=50, feedback_every=100)
    >>> QPA(env, cfg, seed=0, qpa=QPAConfig(episodes=1)).learn(600).pref_env.num_feedback
    20
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from agents.common.replay import ReplayBuffer
from agents.pebble import PEBBLE
from agents.registry import register
from pbrl_gym.errors import ConfigError

__all__ = ["QPA", "QPAConfig", "HybridReplayBuffer"]


@dataclass(frozen=True)
class QPAConfig:
    """QPA's policy-aligned buffer."""

    episodes: int = 10
    """Episodes of the policy-aligned buffer (queries and hybrid replay)."""
    recent_share: float = 0.5
    """Share of each replay batch drawn from the policy-aligned buffer."""

    def __post_init__(self) -> None:
        if self.episodes < 1 or not 0.0 <= self.recent_share <= 1.0:
            raise ConfigError(
                f"QPAConfig: expected episodes >= 1 and recent_share in [0, 1]; got "
                f"episodes={self.episodes}, recent_share={self.recent_share}."
            )


class HybridReplayBuffer(ReplayBuffer):
    """A replay buffer whose batches take ``recent_share`` of their transitions from the last
    ``recent_window`` stored ones (0: uniform batches, as :class:`ReplayBuffer`)."""

    def __init__(self, obs_dim: int, act_dim: int, capacity: int) -> None:
        super().__init__(obs_dim, act_dim, capacity)
        self.recent_window = 0
        self.recent_share = 0.0

    def sample_indices(self, batch_size: int, rng: np.random.Generator) -> np.ndarray:
        """``(batch_size,)`` indices: the first ``round(recent_share * batch_size)`` from the
        last ``recent_window`` transitions, the rest uniform over the buffer."""
        idx = super().sample_indices(batch_size, rng)
        k = int(round(self.recent_share * batch_size)) if self.recent_window else 0
        if k:
            back = rng.integers(0, min(self.recent_window, self.size), size=k)
            idx[:k] = (self.pos - 1 - back) % self.capacity
        return idx


@register("qpa")
class QPA(PEBBLE):
    """PEBBLE with policy-aligned queries and hybrid experience replay.

    Args:
        qpa: The policy-aligned buffer's settings (default :class:`QPAConfig`).
        *args, **kwargs: As :class:`agents.base.OffPolicyAgent`.
    """

    def __init__(self, *args: Any, qpa: QPAConfig | None = None, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.qpa = qpa or QPAConfig()
        self.replay = HybridReplayBuffer(self.obs_dim, self.act_dim, self.cfg.buffer_size)

    @property
    def recent_steps(self) -> int:
        """Steps of the policy-aligned buffer: ``episodes`` times the episode length."""
        return self.qpa.episodes * self._episode_horizon()

    def feedback_round(self, n: int | None, sampler: str | None = None) -> dict[str, float] | None:
        """A feedback round whose pairs come uniformly from the last :attr:`recent_steps` (every
        round, the first included; ``sampler`` does not apply)."""
        return self.pref_env.session.request_feedback(
            n, sampler="uniform", window=self.recent_steps
        )

    def _update(self) -> None:
        if self.reward_learning_started:
            self.replay.recent_window = self.recent_steps
            self.replay.recent_share = self.qpa.recent_share
        super()._update()

    def state_dict(self) -> dict[str, Any]:
        """PEBBLE's checkpoint plus the policy-aligned buffer's settings."""
        return {**super().state_dict(), "qpa": asdict(self.qpa)}

    def load_state_dict(self, d: dict[str, Any]) -> None:
        super().load_state_dict(d)
        if "qpa" in d:
            self.qpa = QPAConfig(**d["qpa"])
