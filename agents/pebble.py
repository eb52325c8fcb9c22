"""PEBBLE (Lee et al. 2021), the baseline STAR builds on, and the true-reward references.

* :class:`PEBBLE`: SAC + unsupervised state-entropy pre-training + critic reset + relabelling
  the whole replay buffer after every reward update (:mod:`agents.base` runs the loop).
* :class:`SACTrue` (``sac-true``): SAC on the true reward, the upper bound used to normalise
  scores (Table 1); no pre-training, no feedback.
* :class:`TD3True` (``td3-true``): the same with TD3, STAR's default backbone.

Example:
    >>> import gymnasium as gym
    >>> agent = SACTrue(gym.make("Pendulum-v1"),
    ...                 SACTrue.default_config().scaled((32,), 32, seed_steps=20), seed=0)
    >>> agent.learn(50).num_steps
    50
"""

from __future__ import annotations

from agents.base import AgentConfig, OffPolicyAgent
from agents.registry import register

__all__ = ["PEBBLE", "SACTrue", "TD3True"]


@register("pebble")
class PEBBLE(OffPolicyAgent):
    """PEBBLE: SAC backbone, no policy regularisation; pass ``backbone="td3"`` for TD3-PEBBLE.

    See :class:`agents.base.OffPolicyAgent` for the arguments.
    """

    @classmethod
    def default_config(cls) -> AgentConfig:
        """SAC backbone, 1000 random + 9000 pre-training steps, feedback every 5000 steps."""
        return AgentConfig(backbone="sac", star=None)


@register("sac-true")
class SACTrue(OffPolicyAgent):
    """SAC trained on the true reward (``info["true_reward"]`` under a PreferenceEnv)."""

    @classmethod
    def default_config(cls) -> AgentConfig:
        """SAC, 1000 random steps, true reward."""
        return AgentConfig(backbone="sac", learned_reward=False, pretrain_steps=0)


@register("td3-true")
class TD3True(OffPolicyAgent):
    """TD3 trained on the true reward."""

    @classmethod
    def default_config(cls) -> AgentConfig:
        """TD3, 1000 random steps, true reward."""
        return AgentConfig(backbone="td3", learned_reward=False, pretrain_steps=0)
