"""The off-policy training loop shared by STAR, PEBBLE and the true-reward references.

Schedule of :meth:`OffPolicyAgent.learn` (PEBBLE's, which STAR keeps; Algorithm 1):

1. ``seed_steps`` uniformly random actions;
2. ``pretrain_steps`` of unsupervised pre-training: the backbone learns from the particle-based
   state-entropy reward (:mod:`agents.common.entropy`) instead of the stored reward;
3. at ``learn_start = seed_steps + pretrain_steps`` the critic is reset, the first feedback
   round runs (``env.request_feedback``) and the whole replay buffer is relabelled; then
   ``critic_warmup`` critic-only gradient steps (if any) fit the critics to the first learned
   reward before the actor trains on them;
4. every ``feedback_every`` steps after that another round, each followed by relabelling,
   until the env's label budget is spent. STAR also trains its conservative critic and
   regularises the actor from ``learn_start`` on.

Agents that learn from the true reward (``learned_reward=False``) skip 2-4.

Example:
    >>> import gymnasium as gym
    >>> from agents.pebble import PEBBLE
    >>> from agents.base import AgentConfig
    >>> from pbrl_gym import PreferenceEnv, ScriptedTeacher
    >>> env = PreferenceEnv(gym.make("Pendulum-v1"), segment_length=10, teacher=ScriptedTeacher(),
    ...                     max_feedback=20, reward_updates=5, seed=0)
    >>> cfg = AgentConfig(backbone="sac").scaled(
    ...     (32,), 32, seed_steps=50, pretrain_steps=50, feedback_every=100)
    >>> agent = PEBBLE(env, cfg, seed=0)
    >>> agent.learn(300).num_steps, env.num_queries
    (300, 20)
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from agents.agent_config import AgentConfig
from agents.common.checkpoint import rebuild
from agents.common.feedback import run_feedback
from agents.common.interrupt import stop_point
from agents.common.loop_state import LoopState
from agents.common.replay import ReplayBuffer
from agents.conservative import ConservativeCritic
from agents.sac import SAC
from agents.td3 import TD3
from pbrl_gym.errors import SpaceError

__all__ = ["AgentConfig", "OffPolicyAgent", "Logger"]

# logger(event, step, info): event is "episode", "train", "feedback" or "eval".
Logger = Callable[[str, int, dict[str, float]], None]


class OffPolicyAgent(LoopState):
    """Off-policy agent (TD3 or SAC backbone, optional STAR regularisation) with PEBBLE's loop.

    Args:
        env: A Box-observation, Box-action env; a :class:`pbrl_gym.PreferenceEnv` with a teacher
            when ``config.learned_reward`` (flatten Dict observations *below* the PreferenceEnv
            with ``gymnasium.wrappers.FlattenObservation``).
        config: Agent configuration; None uses :meth:`default_config`.
        seed: Seeds networks, noise, random actions and the first env reset.
        device: Torch device of the networks.
        env_spec: How to rebuild ``env`` (``agents.common.envs.make_env`` keyword arguments);
            stored in checkpoints so ``agents.load(path)`` can work without an env.
    """

    action_space_kinds = ("box",)

    def __init__(
        self,
        env: gym.Env,
        config: AgentConfig | None = None,
        *,
        seed: int = 0,
        device: str | torch.device = "cpu",
        env_spec: dict[str, Any] | None = None,
    ) -> None:
        self._setup(env, config, seed, device, env_spec)
        if not isinstance(env.observation_space, gym.spaces.Box):
            raise SpaceError(
                f"{type(self).__name__}: expected a Box observation space, got "
                f"{env.observation_space}; wrap the base env in "
                "gymnasium.wrappers.FlattenObservation (below the PreferenceEnv)."
            )
        if not isinstance(env.action_space, gym.spaces.Box):
            raise SpaceError(
                f"{type(self).__name__}: expected a Box action space, got {env.action_space}; "
                "Discrete-action agents are in agents.graph_q / agents.dqn."
            )
        self._find_preference_env()
        self.obs_dim = int(np.prod(env.observation_space.shape))
        self.act_dim = int(np.prod(env.action_space.shape))
        low, high = (
            env.action_space.low.astype(np.float64),
            env.action_space.high.astype(np.float64),
        )
        self._act_low, self._act_scale = low, (high - low) / 2.0
        if self.cfg.backbone == "td3":
            self.backbone: TD3 | SAC = TD3(self.obs_dim, self.act_dim, self.cfg.td3, seed, device)
        else:
            self.backbone = SAC(self.obs_dim, self.act_dim, self.cfg.sac, seed, device)
        gamma = self.backbone.cfg.gamma
        self.conservative = (
            ConservativeCritic(self.obs_dim, self.act_dim, self.cfg.star, gamma, seed, device)
            if self.cfg.policy_regularization
            else None
        )
        self.replay = ReplayBuffer(self.obs_dim, self.act_dim, self.cfg.buffer_size)
        self.longest_episode = 0
        self._start_loop()

    @classmethod
    def default_config(cls) -> AgentConfig:
        """The configuration used when none is given."""
        return AgentConfig()

    # ------------------------------------------------------------------ actions
    def to_env_action(self, a: np.ndarray) -> np.ndarray:
        """Map ``[-1, 1]`` actions to the env's bounds."""
        return (self._act_low + (np.asarray(a, np.float64) + 1.0) * self._act_scale).astype(
            self.env.action_space.dtype
        )

    def from_env_action(self, a: np.ndarray) -> np.ndarray:
        """Map env actions to ``[-1, 1]``."""
        return ((np.asarray(a, np.float64) - self._act_low) / self._act_scale - 1.0).astype(
            np.float32
        )

    def predict(self, obs: np.ndarray, deterministic: bool = True) -> np.ndarray:
        """Env action for ``obs (obs_dim,)`` or a batch ``(B, obs_dim)``."""
        o = np.asarray(obs, np.float32)
        return self.to_env_action(self.backbone.act(o, deterministic=deterministic))

    # ------------------------------------------------------------------ training
    def learn(
        self, total_steps: int, logger: Logger | None = None, progress: Any = None
    ) -> OffPolicyAgent:
        """Train until ``num_steps == total_steps`` (a resumed agent trains the remainder).

        Args:
            total_steps: Env-step count to reach.
            logger: Receives ``(event, step, info)`` for episodes, updates, feedback rounds.
            progress: Optional object with ``update(n)`` (e.g. a tqdm bar), advanced per step.

        Returns:
            ``self``.
        """
        cfg, env = self.cfg, self.env
        log = logger or (lambda *_: None)
        while self.num_steps < total_steps:
            stop_point()  # a deferred Ctrl-C stops here, between two whole steps
            t = self.num_steps
            if self.cfg.learned_reward:
                self._maybe_feedback(t, log)
            if self._obs is None:
                obs, _ = env.reset(seed=self._reset_seed)
                self._reset_seed = None
                self._obs = np.asarray(obs, np.float32).reshape(-1)
                self.replay.end_episode()
                self.backbone.begin_episode(self._episode_horizon())
            if t < cfg.seed_steps:
                a = self.rng.uniform(-1.0, 1.0, self.act_dim).astype(np.float32)
            else:
                a = self.backbone.act(
                    self._obs, pretraining=self.pretraining, labels_spent=self.labels_spent
                )
            next_obs, r, terminated, truncated, info = env.step(self.to_env_action(a))
            next_obs = np.asarray(next_obs, np.float32).reshape(-1)
            true_r = float(info.get("true_reward", r))
            stored = float(r) if cfg.learned_reward else true_r
            self.replay.add(
                self._obs, a, stored, next_obs, terminated=terminated, truncated=truncated,
                true_reward=true_r,
            )  # fmt: skip
            self.stats.add_step(float(r), true_r)
            self._obs = next_obs
            self.num_steps += 1
            if terminated or truncated:
                self.num_episodes += 1
                self.longest_episode = max(self.longest_episode, self.stats.length)
                self.stats.end_episode(self.num_steps, info, bool(terminated), log)
                self._obs = None
            if self.num_steps > cfg.seed_steps:
                self._update()
            self.stats.log_updates(self.num_steps, cfg.log_every, log)
            if progress is not None:
                progress.update(1)
        return self

    @property
    def pretraining(self) -> bool:
        """True from the start until reward learning starts (learned-reward agents only): the
        phase of state-entropy pre-training, without STAR's regularisation."""
        return self.cfg.learned_reward and not self.reward_learning_started

    @property
    def labels_spent(self) -> bool:
        """True once a learned-reward agent's env has asked its whole label budget: no pair is
        asked any more (a web teacher's late answers still update the reward model), and a TD3
        backbone explores with ``final_noise``."""
        pref = self.pref_env  # never None for a learned-reward agent (checked at construction)
        return (
            self.cfg.learned_reward
            and self.reward_learning_started
            and pref.num_queries >= pref.max_feedback
        )

    def _episode_horizon(self) -> int:
        """Expected episode length: the env's limit, else the longest episode so far (1000)."""
        spec = getattr(self.env, "spec", None)
        limit = getattr(spec, "max_episode_steps", None)
        if limit:
            return int(limit)
        return self.longest_episode if self.longest_episode >= 2 else 1000

    def _maybe_feedback(self, t: int, log: Logger) -> None:
        run_feedback(self.schedule, self.pref_env, self.cfg.queries_per_feedback, t, log,
                     self._start_reward_learning, self._after_first_round,
                     self.feedback_round, self.cfg.first_round_sampler)  # fmt: skip

    def feedback_round(self, n: int | None, sampler: str | None = None) -> dict[str, Any] | None:
        """Ask the env for one round of ``n`` labels (``env.request_feedback``, with ``sampler``
        or the env's own); agents that choose their queries otherwise (QPA) override it."""
        return self.pref_env.request_feedback(n, sampler)

    def _start_reward_learning(self) -> None:
        if self.cfg.reset_critic and self.cfg.pretrain_steps > 0:
            self.backbone.reset_critic()
        if self.cfg.reset_actor and self.cfg.pretrain_steps > 0:
            self.backbone.reset_actor()

    def _after_first_round(self) -> dict[str, float]:
        warmup = self.cfg.critic_warmup
        warmup = self.replay.size // 2 if warmup is None else warmup
        return self.warmup_critics(warmup) if warmup else {}

    def relabel(self) -> None:
        """Overwrite every stored reward with the current reward model's prediction."""
        model, shape = self.pref_env.reward_model, self.pref_env.observation_space.shape
        self.replay.relabel(  # the buffer holds flat rows; the model takes the env's shape
            lambda o, a: model.relabel(o.reshape(len(o), *shape), self.to_env_action(a)),
            chunk=65536,
        )
        if self.cfg.normalize_reward and self.replay.size > 1:
            self.rescale_reward()

    def warmup_critics(self, n: int) -> dict[str, float]:
        """``n`` critic-only gradient steps on the stored (learned) rewards; the actor is unchanged.

        Each step updates the backbone's critics (and their targets at the usual rate) and, with
        STAR, ``Q_xi`` and ``V_xi``, on the batches :meth:`_update` would draw.

        Returns:
            The mean critic loss of the last tenth of the steps, as ``warmup_critic_loss``.
        """
        losses = []
        n_step = self.backbone.cfg.n_step
        for _ in range(n):
            batch = self._sample(self.backbone.cfg.batch_size, n_step)
            losses.append(self.backbone.update_critic(batch)["critic_loss"])
            if self.conservative is not None:
                self._update_conservative(batch, n_step)
        tail = losses[-max(1, n // 10) :]
        return {"warmup_steps": float(n), "warmup_critic_loss": float(np.mean(tail))}

    def rescale_reward(self) -> None:
        """Set :attr:`reward_scale` so that sampled rewards have std 1 over the replay buffer."""
        std = float(self.replay.reward[: self.replay.size].std())
        self.reward_scale = 1.0 / max(std, 1e-6)
        if self.conservative is not None:
            self.conservative.reward_scale = self.reward_scale

    def _sample(self, n: int, n_step: int = 1) -> dict[str, torch.Tensor]:
        gamma = self.backbone.cfg.gamma
        batch = self.replay.sample(n, self.rng, self.device, n_step=n_step, gamma=gamma)
        if self.reward_scale != 1.0:
            batch["reward"] = batch["reward"] * self.reward_scale
        return batch

    def _update_conservative(self, batch: dict[str, torch.Tensor], n_step: int) -> dict[str, float]:
        """One step of STAR's ``Q_xi`` / ``V_xi`` on ``batch`` (the backbone's), or on a batch of
        their own size when the sizes differ or ``batch`` holds ``n_step > 1`` returns (Eq. (9)
        needs one-step transitions)."""
        assert self.conservative is not None
        if self.conservative.cfg.batch_size != self.backbone.cfg.batch_size or n_step > 1:
            batch = self._sample(self.conservative.cfg.batch_size)
        return self.conservative.update(batch)

    def _update(self) -> None:
        entropy_reward = self.pretraining and self.cfg.pretrain_steps > 0
        # the entropy reward is per transition: one-step targets while it is in use
        n_step = 1 if entropy_reward else self.backbone.cfg.n_step
        batch = self._sample(self.backbone.cfg.batch_size, n_step)
        regularizer = None
        info: dict[str, float] = {}
        if entropy_reward:
            particles = torch.from_numpy(self.replay.obs[: self.replay.size]).to(self.device)
            batch["reward"] = self.entropy(batch["obs"], particles)  # PEBBLE: r(s_t)
        if self.conservative is not None and not self.pretraining:
            if self.num_steps % self.conservative.cfg.update_every == 0:
                info.update(self._update_conservative(batch, n_step))
            sigma = getattr(self.backbone, "policy_std", None)
            regularizer = self.conservative.regularizer(self.backbone.kind, sigma)
        info.update(self.backbone.update(batch, regularizer))
        self.stats.add_update(info)

    # ------------------------------------------------------------------ checkpoints
    def state_dict(self) -> dict[str, Any]:
        """Agent checkpoint: config, networks, replay, counters, RNG and the env's preference
        state (reward model, labelled pairs, counters)."""
        return {
            **self._loop_state(),
            "backbone": self.backbone.state_dict(),
            "conservative": None if self.conservative is None else self.conservative.state_dict(),
            "replay": self.replay.state_dict(),
            "longest_episode": self.longest_episode,
        }

    def load_state_dict(self, d: dict[str, Any]) -> None:
        """Restore :meth:`state_dict` into an agent built with the same config and env."""
        self.backbone.load_state_dict(d["backbone"])
        if self.conservative is not None and d["conservative"] is not None:
            self.conservative.load_state_dict(d["conservative"])
        self.replay.load_state_dict(d["replay"])
        self.longest_episode = int(d["longest_episode"])
        self._load_loop_state(d)
        if self.conservative is not None:
            self.conservative.reward_scale = self.reward_scale

    @classmethod
    def from_checkpoint(
        cls, checkpoint: dict[str, Any], env: gym.Env | None = None, device: str | None = None
    ) -> OffPolicyAgent:
        """Rebuild an agent from :meth:`state_dict` output (used by ``agents.load``)."""
        return rebuild(cls, checkpoint, AgentConfig.from_dict, env, device)
