"""``AgentConfig``: the configuration of the continuous off-policy agents (STAR, PEBBLE, the
true-reward references).

Example:
    >>> cfg = AgentConfig(backbone="sac")
    >>> AgentConfig.from_dict(cfg.to_dict()) == cfg
    True
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace
from typing import Any, Literal

from agents.common.checkpoint import config_from_dict
from agents.conservative import STARConfig
from agents.sac import SACConfig
from agents.td3 import TD3Config
from pbrl_gym.errors import ConfigError
from pbrl_gym.sampling import SAMPLERS

__all__ = ["AgentConfig"]


@dataclass(frozen=True)
class AgentConfig:
    """Everything an off-policy agent needs besides the environment."""

    backbone: Literal["td3", "sac"] = "td3"
    """Actor-critic backbone."""
    td3: TD3Config = TD3Config()
    """TD3 hyper-parameters (used when ``backbone == "td3"``)."""
    sac: SACConfig = SACConfig()
    """SAC hyper-parameters (used when ``backbone == "sac"``)."""
    star: STARConfig | None = None
    """STAR's conservative critic and policy regulariser; None (or eta = 0) disables them."""
    learned_reward: bool = True
    """Learn from preferences (the env must be a PreferenceEnv with a teacher); False trains on
    the true reward (``info["true_reward"]`` of a PreferenceEnv, else the env's reward)."""
    buffer_size: int = 1_000_000
    """Replay capacity."""
    seed_steps: int = 1000
    """Initial uniformly random steps; gradient updates start after them."""
    pretrain_steps: int = 9000
    """Unsupervised state-entropy pre-training steps after the seed steps (0 disables)."""
    feedback_every: int = 5000
    """Env steps between feedback rounds after the first (K in Algorithm 1)."""
    queries_per_feedback: int | None = None
    """Pairs per feedback round; None uses the env's ``queries_per_feedback``."""
    first_round_sampler: str | None = "uniform"
    """Query sampler of the first feedback round (PEBBLE's code: uniform, since the ensemble's
    disagreement means nothing before it has seen a label); None: the env's ``sampler``."""
    reset_critic: bool = True
    """Re-initialise the critic when reward learning starts (PEBBLE)."""
    reset_actor: bool = False
    """Also re-initialise the actor then (the pre-trained data is kept)."""
    critic_warmup: int | None = 0
    """Critic-only gradient steps on the relabelled replay right after the first feedback round
    (after the critic reset): the backbone's critics, and STAR's ``Q_xi`` and ``V_xi``, fit the
    first learned reward before the actor is trained on them. None: half the transitions
    stored by then (5000 on PEBBLE's 100k-step schedule, whose first round comes at step
    10000). 0: none (PEBBLE's schedule); the actor's first steps on the learned reward then
    follow freshly initialised critics."""
    knn_k: int = 5
    """Rank k of the other neighbour (the state itself not counted) whose distance is the
    state-entropy reward (PEBBLE's 5)."""
    log_every: int = 1000
    """Env steps between ``"train"`` logger events (averaged update info)."""
    normalize_reward: bool = True
    """Divide learned rewards by their std over the replay buffer (recomputed at every
    relabelling; no shift, so terminal states keep value 0). PMR bounds the learned reward's
    scale (segment-return margins of log((1-eps)/eps)), and TD3's fixed exploration noise and
    policy gradient are sensitive to tiny reward scales."""

    def __post_init__(self) -> None:
        if self.first_round_sampler is not None and self.first_round_sampler not in SAMPLERS:
            raise ConfigError(
                f"AgentConfig.first_round_sampler={self.first_round_sampler!r}: expected None or "
                f"one of {sorted(SAMPLERS)}."
            )
        if self.backbone not in ("td3", "sac"):
            raise ConfigError(f"AgentConfig.backbone={self.backbone!r}: expected 'td3' or 'sac'.")
        for name in ("buffer_size", "feedback_every", "knn_k", "log_every"):
            if getattr(self, name) < 1:
                raise ConfigError(f"AgentConfig.{name}={getattr(self, name)}: expected >= 1.")
        for name in ("seed_steps", "pretrain_steps", "critic_warmup"):
            if (getattr(self, name) or 0) < 0:
                raise ConfigError(f"AgentConfig.{name}={getattr(self, name)}: expected >= 0.")

    @property
    def learn_start(self) -> int:
        """Step at which reward learning (and STAR's regularisation) starts."""
        return self.seed_steps + (self.pretrain_steps if self.learned_reward else 0)

    @property
    def policy_regularization(self) -> bool:
        return self.star is not None and self.star.eta > 0

    def paper_scale(self) -> AgentConfig:
        """The paper's GPU sizes (2x1024 networks, batch 1024) for every component."""
        return replace(
            self,
            td3=self.td3.paper_scale(),
            sac=self.sac.paper_scale(),
            star=None if self.star is None else self.star.paper_scale(),
        )

    def scaled(
        self, hidden_sizes: tuple[int, ...], batch_size: int, **overrides: Any
    ) -> AgentConfig:
        """Every network resized to ``hidden_sizes`` and batch ``batch_size``, plus overrides."""
        size = {"hidden_sizes": tuple(hidden_sizes), "batch_size": batch_size}
        star = None if self.star is None else replace(self.star, **size)
        return replace(
            self, td3=replace(self.td3, **size), sac=replace(self.sac, **size), star=star,
            **overrides,
        )  # fmt: skip

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> AgentConfig:
        """Inverse of :meth:`to_dict` (tuples restored, unknown keys rejected)."""
        return config_from_dict(cls, d)
