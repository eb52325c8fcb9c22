"""Configurations of the discrete agents (:mod:`agents.dqn`).

Example:
    >>> cfg = DiscreteAgentConfig(dqn=DQNConfig(hidden_sizes=(32,)), seed_steps=10)
    >>> DiscreteAgentConfig.from_dict(cfg.to_dict()) == cfg
    True
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace
from typing import Any, Literal

from agents.common.checkpoint import config_from_dict
from agents.discrete_losses import RegularizedTDConfig, TDConfig
from pbrl_gym.errors import ConfigError
from pbrl_gym.sampling import SAMPLERS

__all__ = ["DQNConfig", "DiscreteAgentConfig"]


@dataclass(frozen=True)
class DQNConfig:
    """DQN hyper-parameters (CPU-sized defaults; the paper's are in the field docs)."""

    gamma: float = 0.99
    """Discount (Table 8a: 0.99)."""
    lr: float = 1e-3
    """Adam learning rate (Table 8b: 3e-4, for 1e6-step runs)."""
    batch_size: int = 256
    """Transitions per gradient step (Table 8a: 1024)."""
    hidden_sizes: tuple[int, ...] = (256, 256)
    """Hidden widths of Q_theta (Table 8a: 1024, 1024)."""
    tau: float = 0.01
    """Polyak rate of the target network (Table 8a: 0.005, for 1e6-step runs)."""
    target_update_every: int = 1
    """Gradient steps between target updates (Table 8a: 2)."""
    grad_clip: float = 10.0
    """Max gradient norm (> 0; ``math.inf`` turns clipping off)."""
    eps_start: float = 1.0
    """Initial epsilon of the epsilon-greedy policy."""
    eps_end: float = 0.05
    """Final epsilon (also used by ``predict(deterministic=False)``)."""
    eps_decay_steps: int = 20_000
    """Env steps over which epsilon decays linearly."""
    train_every: int = 1
    """Env steps per gradient step."""
    double_q: bool = False
    """Double DQN target: the online network picks the next action, the target network values
    it (van Hasselt et al., 2016; less over-estimation from the max over noisy estimates)."""
    n_step: int = 1
    """Steps of the TD target: ``y = sum_{j<n} gamma^j r_{t+j} + gamma^n max_a Q(s_{t+n}, a)``,
    cut at episode ends (1: the one-step target of the paper; Rainbow uses 3). Pre-training's
    state-entropy reward always uses one step."""
    network: str = "mlp"
    """``"mlp"`` on the flattened observation, or ``"cnn"`` for ``(H, W, C)`` Box observations
    such as Sokoban's image (slower per update on a CPU: about 12x with the default layers)."""
    conv_channels: tuple[int, ...] = (32, 64)
    """CNN only: output channels of its 3x3 convolutions."""
    conv_hidden: tuple[int, ...] = (256,)
    """CNN only: widths of its fully connected layers (``hidden_sizes`` is the MLP's)."""

    def __post_init__(self) -> None:
        TDConfig(self.gamma, double_q=self.double_q)
        positive = ("batch_size", "target_update_every", "eps_decay_steps", "train_every", "n_step")
        for name in positive:
            if getattr(self, name) < 1:
                raise ConfigError(f"DQNConfig.{name}={getattr(self, name)}: expected >= 1.")
        if not (0.0 <= self.eps_end <= self.eps_start <= 1.0):
            raise ConfigError(
                f"DQNConfig: expected 0 <= eps_end <= eps_start <= 1, got "
                f"eps_start={self.eps_start}, eps_end={self.eps_end}."
            )
        if self.network not in ("mlp", "cnn"):
            raise ConfigError(f"DQNConfig.network={self.network!r}: expected 'mlp' or 'cnn'.")
        for name in ("hidden_sizes", "conv_channels", "conv_hidden"):
            widths = getattr(self, name)
            if not all(isinstance(w, int) and w >= 1 for w in widths):
                raise ConfigError(
                    f"DQNConfig.{name}={widths!r}: expected a tuple of positive ints."
                )
        if self.network == "cnn" and not self.conv_channels:
            raise ConfigError("DQNConfig.conv_channels=(): the CNN needs at least one layer.")
        if not 0.0 < self.tau <= 1.0 or self.lr <= 0:
            raise ConfigError(
                f"DQNConfig: expected 0 < tau <= 1 and lr > 0, got {self.tau}, {self.lr}."
            )
        if not self.grad_clip > 0:  # a negative norm would reverse the gradients, 0 zero them
            raise ConfigError(
                f"DQNConfig.grad_clip={self.grad_clip!r}: expected a max gradient norm > 0 "
                "(math.inf for no clipping)."
            )


@dataclass(frozen=True)
class DiscreteAgentConfig:
    """Everything a discrete agent needs besides the environment."""

    dqn: DQNConfig = field(default_factory=DQNConfig)
    """DQN hyper-parameters."""
    eta: float = 0.1
    """STAR's regulariser weight in Eq. (12) (Table 8b: 0.1); 0 turns STAR into PEBBLE."""
    temperature: float = 1.0
    """Temperature of STAR's reference policy softmax(Q-hat / temperature) over dA(s)."""
    temperature_units: Literal["reward_model", "scaled"] = "reward_model"
    """Units of the values both softmaxes of Eq. (12)'s KL see. ``"reward_model"``: Q_theta
    and Q-hat divided by the factor ``normalize_reward`` multiplied the learned rewards by, so
    the policies have the paper's shape on unscaled rewards whatever the factor (as
    ``STARConfig.beta_units``); ``"scaled"``: the values as stored (the behaviour before this
    option; about 9x sharper policies on Sokoban, changing at every relabel)."""
    graph_batch_size: int = 32
    """Transitions of the backward Q-hat sweep per gradient step (Table 8b: 32)."""
    learned_reward: bool = True
    """Learn from preferences (needs a PreferenceEnv with a teacher); False: true reward."""
    buffer_size: int = 1_000_000
    """Replay (graph) capacity in transitions (Table 8b: 1e6)."""
    seed_steps: int = 1000
    """Initial uniformly random steps; gradient steps start after them."""
    pretrain_steps: int = 9000
    """State-entropy pre-training steps after the seed steps (0 disables)."""
    feedback_every: int = 5000
    """Env steps between feedback rounds after the first (Table 8b: 5000)."""
    queries_per_feedback: int | None = None
    """Pairs per round; None uses the env's ``queries_per_feedback``."""
    first_round_sampler: str | None = "uniform"
    """Query sampler of the first feedback round (PEBBLE's code: uniform, since the ensemble's
    disagreement means nothing before it has seen a label); None: the env's ``sampler``."""
    reset_q: bool = True
    """Re-initialise Q_theta when reward learning starts (PEBBLE's critic reset)."""
    knn_k: int = 5
    """Rank k of the other neighbour (the state itself not counted) whose distance is the
    state-entropy reward (PEBBLE's 5)."""
    entropy_particles: int = 2048
    """Stored observations (drawn at random) the kNN entropy of a batch is measured against,
    together with the batch's own states."""
    log_every: int = 1000
    """Env steps between ``"train"`` logger events."""
    normalize_reward: bool = True
    """Divide learned rewards by their root-mean-square over the stored transitions (recomputed
    at every relabelling; no shift, so the end of an episode stays worth 0). A reward learned
    from preferences has no units of its own: on a sparse task it can come out as a small
    per-step cost (Sokoban: about -0.12 per step and nothing extra for solving, where the true
    reward pays +10), and the action gaps of its Q-values are then too small for the Q-network
    to resolve. After the division the stored rewards have unit RMS. Never applied to the true
    reward or to the pre-training's entropy reward."""

    def __post_init__(self) -> None:
        if self.first_round_sampler is not None and self.first_round_sampler not in SAMPLERS:
            raise ConfigError(
                f"DiscreteAgentConfig.first_round_sampler={self.first_round_sampler!r}: "
                f"expected None or one of {sorted(SAMPLERS)}."
            )
        RegularizedTDConfig(self.dqn.gamma, self.eta, self.temperature)
        if self.temperature_units not in ("reward_model", "scaled"):
            raise ConfigError(
                f"DiscreteAgentConfig.temperature_units={self.temperature_units!r}: expected "
                "'reward_model' or 'scaled'."
            )
        positive = (
            "graph_batch_size", "buffer_size", "feedback_every", "knn_k", "log_every",
            "entropy_particles",
        )  # fmt: skip
        for name in positive:
            if getattr(self, name) < 1:
                raise ConfigError(
                    f"DiscreteAgentConfig.{name}={getattr(self, name)}: expected >= 1."
                )
        for name in ("seed_steps", "pretrain_steps"):
            if getattr(self, name) < 0:
                raise ConfigError(
                    f"DiscreteAgentConfig.{name}={getattr(self, name)}: expected >= 0."
                )
        if self.queries_per_feedback is not None and self.queries_per_feedback < 1:
            raise ConfigError(
                f"DiscreteAgentConfig.queries_per_feedback={self.queries_per_feedback}: expected "
                "None (the env's queries_per_feedback) or >= 1."
            )

    @property
    def learn_start(self) -> int:
        """Step at which reward learning (and STAR's regularisation) starts."""
        return self.seed_steps + (self.pretrain_steps if self.learned_reward else 0)

    def paper_scale(self) -> DiscreteAgentConfig:
        """The paper's sizes: 2x1024 Q-network, batch 1024 (Table 8a)."""
        return self.scaled((1024, 1024), 1024)

    def scaled(self, hidden_sizes: tuple[int, ...], batch_size: int) -> DiscreteAgentConfig:
        """A copy with other Q-network widths and batch size."""
        dqn = replace(self.dqn, hidden_sizes=tuple(hidden_sizes), batch_size=int(batch_size))
        return replace(self, dqn=dqn)

    def to_dict(self) -> dict[str, Any]:
        """Plain-dict form for checkpoints."""
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> DiscreteAgentConfig:
        """Inverse of :meth:`to_dict`."""
        return config_from_dict(cls, d)
