"""Discrete-action agents: STAR (graph Q-hat + regularised DQN), discrete PEBBLE, true-reward DQN.

All three share one loop (PEBBLE's schedule, :mod:`agents.common.feedback`: random steps,
state-entropy pre-training, a Q-network reset and the first feedback round at ``learn_start``,
more rounds every ``feedback_every`` steps) and one replay memory, the
:class:`agents.graph_q.TransitionGraph`, relabelled at every reward update
(``PreferenceEnv.on_reward_update``) in units of the learned reward's root-mean-square.

* ``star-discrete`` (:class:`STARDQN`): from ``learn_start`` on, Q-hat is backed up by Eq. (11)
  (the finished episode in reverse order at every episode end, plus ``graph_batch_size``
  transitions of the backward sweep per gradient step) and Q_theta minimises Eq. (12), whose
  softmaxes see the values in the reward model's units (``temperature_units``).
* ``pebble-discrete`` (:class:`PEBBLEDQN`): the same without Q-hat and L_reg.
* ``dqn-true`` (:class:`TrueRewardDQN`): DQN on the env's true reward, no pre-training.

Actions follow an epsilon-greedy policy whose epsilon decays linearly from ``eps_start`` to
``eps_end`` over ``eps_decay_steps`` env steps.

The registered agents are in :mod:`agents.discrete_agents`.
"""

from __future__ import annotations

import time
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from agents.common.checkpoint import check_env_spaces, rebuild
from agents.common.feedback import run_feedback
from agents.common.interrupt import stop_point
from agents.common.loop_state import LoopState
from agents.common.networks import QNets
from agents.common.targets import polyak_update
from agents.discrete_config import DiscreteAgentConfig, DQNConfig
from agents.discrete_losses import (
    RegularizedTDConfig,
    in_sample_kl,
    regularized_td_loss,
    td_loss,
)
from agents.graph_q import GraphQConfig, TransitionGraph
from pbrl_gym.errors import SpaceError
from pbrl_gym.spaces import FeatureEncoder

__all__ = [
    "DQNConfig",
    "DiscreteAgentConfig",
    "DiscreteAgent",
    "GreedyCritic",
    "td_loss",
    "regularized_td_loss",
    "in_sample_kl",
]


def _image_shape(space: gym.Space, network: str, who: str) -> tuple[int, ...] | None:
    is_image = isinstance(space, gym.spaces.Box) and len(space.shape) == 3
    if network == "cnn" and not is_image:
        raise SpaceError(
            f"{who}: network='cnn' expects a Box observation space of shape (H, W, C), "
            f"got {space}; use network='mlp'."
        )
    return tuple(space.shape) if network == "cnn" else None


class GreedyCritic:
    """Q_theta seen as the critic of its greedy policy (``agents.evaluation``'s Q diagnostics).

    Observations are tensors of raw observations, flattened to ``(B, D)`` or ``(B, 1)``
    (Discrete indices); actions are ``(B,)`` indices.
    """

    def __init__(self, agent: DiscreteAgent) -> None:
        self.agent = agent
        self.cfg = agent.cfg.dqn

    def policy_action(self, obs: torch.Tensor) -> torch.Tensor:
        """Greedy actions ``(B,)`` (indices from 0)."""
        return self.agent.q_values(obs.cpu().numpy()).argmax(dim=1)

    def q_value(self, obs: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
        """``Q_theta(s, a)`` -> ``(B,)``."""
        q = self.agent.q_values(obs.cpu().numpy())
        return q.gather(1, act.long().reshape(-1, 1).to(q.device)).squeeze(1)


class DiscreteAgent(LoopState):
    """DQN-based agent with PEBBLE's preference loop over a graph replay memory.

    Args:
        env: Any env with a Discrete action space and Box or Discrete observations; a
            :class:`pbrl_gym.PreferenceEnv` with a teacher when ``config.learned_reward``.
        config: Agent configuration; None uses :meth:`default_config`.
        seed: Seeds networks, exploration and the first env reset.
        device: Torch device of the networks.
        env_spec: How to rebuild ``env`` (``agents.common.envs.make_env`` keyword arguments);
            stored in checkpoints so ``agents.load(path)`` can work without an env.

    Example:
        >>> import gymnasium as gym
        >>> from agents.discrete_agents import TrueRewardDQN
        >>> cfg = DiscreteAgentConfig(dqn=DQNConfig(hidden_sizes=(16,), batch_size=16),
        ...                           seed_steps=20)
        >>> agent = TrueRewardDQN(gym.make("FrozenLake-v1"), cfg, seed=0).learn(50)
        >>> int(agent.predict(0)) in range(4)
        True
    """

    action_space_kinds = ("discrete",)
    regularized = False

    def __init__(
        self,
        env: gym.Env,
        config: DiscreteAgentConfig | None = None,
        *,
        seed: int = 0,
        device: str | torch.device = "cpu",
        env_spec: dict[str, Any] | None = None,
    ) -> None:
        self._setup(env, config, seed, device, env_spec)
        name = type(self).__name__
        if not isinstance(env.action_space, gym.spaces.Discrete):
            raise SpaceError(
                f"{name}: expected a Discrete action space, got {env.action_space}; "
                "continuous-action agents are 'star', 'pebble', 'sac-true', 'td3-true'."
            )
        obs_space = env.observation_space
        if not isinstance(obs_space, gym.spaces.Box | gym.spaces.Discrete):
            raise SpaceError(
                f"{name}: expected a Box or Discrete observation space, got {obs_space}; "
                "flatten Dict observations with gymnasium.wrappers.FlattenObservation."
            )
        self._find_preference_env()
        self.num_actions = int(env.action_space.n)
        self._act_start = int(env.action_space.start)
        self.encoder = FeatureEncoder(obs_space, gym.spaces.Discrete(self.num_actions))
        obs_dtype = np.int64 if isinstance(obs_space, gym.spaces.Discrete) else obs_space.dtype
        self.memory = TransitionGraph(
            tuple(obs_space.shape or ()),
            obs_dtype,
            self.num_actions,
            GraphQConfig(self.cfg.buffer_size, self.cfg.dqn.gamma, self.cfg.graph_batch_size),
        )
        self._image_shape = _image_shape(obs_space, self.cfg.dqn.network, name)
        self.nets = self._build_nets(self.seed)
        self.nets.q.to(self.device)
        self.nets.target.to(self.device)
        self.optimizer = torch.optim.Adam(self.nets.q.parameters(), lr=self.cfg.dqn.lr)
        self.backbone = GreedyCritic(self)
        self.loss_cfg = RegularizedTDConfig(
            self.cfg.dqn.gamma,
            self.cfg.eta,
            self.cfg.temperature,
            double_q=self.cfg.dqn.double_q,
        )
        self.num_updates = 0
        self.timing = {"graph_s": 0.0, "relabel_s": 0.0, "learn_s": 0.0}
        self._start_loop()

    @classmethod
    def default_config(cls) -> DiscreteAgentConfig:
        """The configuration used when none is given."""
        return DiscreteAgentConfig()

    @property
    def uses_graph_q(self) -> bool:
        """Whether Q-hat is maintained and Eq. (12)'s regulariser is active."""
        return self.regularized and self.cfg.eta > 0

    # ------------------------------------------------------------------ acting
    def _epsilon(self) -> float:
        c = self.cfg.dqn
        frac = min(1.0, self.num_steps / c.eps_decay_steps)
        return c.eps_start + frac * (c.eps_end - c.eps_start)

    def _encode(self, obs: Any) -> torch.Tensor:
        return torch.from_numpy(self.encoder.encode_obs(obs)).to(self.device)

    def _as_batch(self, obs: Any) -> tuple[np.ndarray, bool]:
        """``(batch of raw observations, whether a single one was given)``; flattened Box
        observations (``(D,)`` or ``(B, D)``) are reshaped to the space's shape."""
        arr = np.asarray(obs)
        shape = tuple(self.env.observation_space.shape or ())
        size = int(np.prod(shape)) if shape else 1
        if arr.shape == shape:
            return arr[None], True
        if arr.ndim == 1 and arr.size == size:
            return arr.reshape(1, *shape), True
        if arr.shape[1:] == shape:
            return arr, False
        if arr.ndim == 2 and arr.shape[1] == size:
            return arr.reshape(arr.shape[0], *shape), False
        raise SpaceError(
            f"{type(self).__name__}.predict: expected an observation of shape {shape} (or a batch "
            f"of them, possibly flattened), got an array of shape {arr.shape}."
        )

    def q_values(self, obs: Any) -> torch.Tensor:
        """``Q_theta(s, .)`` of a batch of raw (or flattened) observations -> ``(B, A)``."""
        batch, _ = self._as_batch(obs)
        return self.nets.q(self._encode(batch))

    def predict(self, obs: Any, deterministic: bool = True) -> Any:
        """Greedy (or ``eps_end``-greedy) action for one observation or a batch.

        Args:
            obs: One observation of the env's observation space, or a batch of them (flattened
                Box observations are accepted).
            deterministic: Greedy if True, else epsilon-greedy with ``eps_end``.

        Returns:
            An ``np.int64`` action, or ``(B,)`` int64 actions for a batch.
        """
        batch, single = self._as_batch(obs)
        with torch.no_grad():
            act = self.nets.q(self._encode(batch)).argmax(dim=1).cpu().numpy()
        if not deterministic:
            explore = self.rng.random(act.shape[0]) < self.cfg.dqn.eps_end
            act = np.where(explore, self.rng.integers(0, self.num_actions, act.shape[0]), act)
        act = act.astype(np.int64) + self._act_start
        return act[0] if single else act

    # ------------------------------------------------------------------ training
    def learn(self, total_steps: int, logger: Any = None, progress: Any = None) -> DiscreteAgent:
        """Train until ``num_steps == total_steps`` (a resumed agent trains the remainder).

        Args:
            total_steps: Env-step count to reach.
            logger: ``logger(event, step, info)`` for ``"episode"``, ``"train"`` and
                ``"feedback"`` events.
            progress: Optional object with ``update(n)`` (e.g. a tqdm bar).

        Returns:
            ``self``.
        """
        cfg, env = self.cfg, self.env
        log = logger or (lambda *_: None)
        start = time.perf_counter()
        while self.num_steps < total_steps:
            stop_point()  # a deferred Ctrl-C stops here, between two whole steps
            t = self.num_steps
            if cfg.learned_reward:
                self._maybe_feedback(t, log)
            if self._obs is None:
                self._obs, _ = env.reset(seed=self._reset_seed)
                self._reset_seed = None
            if t < cfg.seed_steps or self.rng.random() < self._epsilon():
                a = int(self.rng.integers(self.num_actions))
            else:
                a = int(self.predict(self._obs)) - self._act_start
            next_obs, r, terminated, truncated, info = env.step(a + self._act_start)
            true_r = float(info.get("true_reward", r))
            stored = float(r) * self.reward_scale if cfg.learned_reward else true_r
            self.memory.add(
                self._obs, a, stored, next_obs, terminated=bool(terminated),
                truncated=bool(truncated),
            )  # fmt: skip
            self.stats.add_step(float(r), true_r)
            self._obs = next_obs
            self.num_steps += 1
            if terminated or truncated:
                self._end_episode(info, bool(terminated), log)
            if self.num_steps > cfg.seed_steps and self.num_steps % cfg.dqn.train_every == 0:
                self._update()
            self.stats.log_updates(self.num_steps, cfg.log_every, log)
            if progress is not None:
                progress.update(1)
        self.timing["learn_s"] += time.perf_counter() - start
        return self

    def _end_episode(self, info: dict[str, Any], terminated: bool, log: Any) -> None:
        if self.uses_graph_q and self.reward_learning_started:
            t0 = time.perf_counter()
            self.memory.update_recent(self.stats.length)
            self.timing["graph_s"] += time.perf_counter() - t0
        self.num_episodes += 1
        self.stats.end_episode(self.num_steps, info, terminated, log)
        self._obs = None

    def _maybe_feedback(self, t: int, log: Any) -> None:
        run_feedback(self.schedule, self.pref_env, self.cfg.queries_per_feedback, t, log,
                     self._start_reward_learning, dict,
                     first_sampler=self.cfg.first_round_sampler)  # fmt: skip

    def _start_reward_learning(self) -> None:
        if self.cfg.reset_q and self.cfg.pretrain_steps > 0:
            self._reset_q()

    def _build_nets(self, seed: int) -> QNets:
        return QNets.build(
            self.encoder.obs_dim,
            self.num_actions,
            self.cfg.dqn.hidden_sizes,
            seed,
            self._image_shape,
            (self.cfg.dqn.conv_channels, self.cfg.dqn.conv_hidden),
        )

    def _reset_q(self) -> None:
        fresh = self._build_nets(self.seed + 1)
        self.nets.q.load_state_dict(fresh.q.state_dict())
        self.nets.target.load_state_dict(fresh.q.state_dict())
        self.optimizer = torch.optim.Adam(self.nets.q.parameters(), lr=self.cfg.dqn.lr)

    def relabel(self) -> dict[str, float]:
        """Overwrite every stored r-hat(s, a) with the current reward model's prediction, times
        the new :attr:`reward_scale` (``cfg.normalize_reward``; Q-hat is rescaled with it)."""
        model = self.pref_env.reward_model
        if self.reward_scale != 1.0:  # Q-hat back to the reward model's units
            self.memory.scale_rewards(1.0 / self.reward_scale)
            self.reward_scale = 1.0
        out = self.memory.relabel(lambda o, a: model.relabel(o, a + self._act_start))
        if self.cfg.normalize_reward and self.memory.size > 0:
            stored = self.memory.transition_reward[: self.memory.size].astype(np.float64)
            self.reward_scale = 1.0 / max(float(np.sqrt(np.mean(stored**2))), 1e-6)
            self.memory.scale_rewards(self.reward_scale)
        self.timing["relabel_s"] += out["graph/relabel_s"]
        out["graph/reward_scale"] = self.reward_scale
        return out

    def _batch(self, n_step: int) -> dict[str, torch.Tensor]:
        b = self.memory.sample(self.cfg.dqn.batch_size, self.rng, n_step)
        dev = self.device
        out = {
            "obs": self._encode(b["obs"]),
            "next_obs": self._encode(b["next_obs"]),
            "act": torch.from_numpy(b["act"]).to(dev),
            "reward": torch.from_numpy(b["reward"]).to(dev),
            "terminated": torch.from_numpy(b["terminated"].astype(np.float32)).to(dev),
            "discount": torch.from_numpy(b["discount"]).to(dev),
            "qhat": torch.from_numpy(b["qhat"]).to(dev),
            "mask": torch.from_numpy(b["mask"]).to(dev),
        }
        if self.uses_graph_q and self.cfg.temperature_units == "reward_model":  # Eq. (12)'s KL
            out["reward_scale"] = torch.tensor(self.reward_scale, dtype=torch.float32, device=dev)
        return out

    def _update(self) -> None:
        pretraining = self.cfg.learned_reward and not self.reward_learning_started
        batch = self._batch(1 if pretraining else self.cfg.dqn.n_step)
        if pretraining:
            if self.cfg.pretrain_steps > 0:
                n = len(self.memory)
                idx = self.rng.integers(0, n, size=min(n, self.cfg.entropy_particles))
                sample = self._encode(self.memory.obs[self.memory.src[idx]])
                particles = torch.cat([batch["obs"], sample])  # each state among the particles
                batch["reward"] = self.entropy(batch["obs"], particles)
            loss, info = td_loss(batch, self.nets, self.loss_cfg)
        elif self.uses_graph_q:
            t0 = time.perf_counter()
            info = self.memory.update(self.cfg.graph_batch_size)
            self.timing["graph_s"] += time.perf_counter() - t0
            loss, more = regularized_td_loss(batch, self.nets, self.loss_cfg)
            info.update(more)
        else:
            loss, info = td_loss(batch, self.nets, self.loss_cfg)
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(self.nets.q.parameters(), self.cfg.dqn.grad_clip)
        self.optimizer.step()
        self.num_updates += 1
        if self.num_updates % self.cfg.dqn.target_update_every == 0:
            polyak_update(self.nets.target, self.nets.q, self.cfg.dqn.tau)
        info["epsilon"] = self._epsilon()
        self.stats.add_update(info)

    # ------------------------------------------------------------------ checkpoints
    def state_dict(self) -> dict[str, Any]:
        """Checkpoint: config, networks, optimiser, graph memory, counters, RNG, the env's
        spaces and its preference state (reward model, labelled pairs, counters)."""
        return {
            **self._loop_state(),
            "q": self.nets.q.state_dict(),
            "q_target": self.nets.target.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "memory": self.memory.state_dict(),
            "num_updates": self.num_updates,
        }

    def load_state_dict(self, d: dict[str, Any]) -> None:
        """Restore :meth:`state_dict` into an agent built with the same config and env.

        Raises:
            CheckpointError: If the checkpoint records other observation or action spaces
                than this agent's env has.
            ConfigError: If the memory's observations or actions do not fit this agent
                (checkpoints written before the spaces were recorded).
        """
        check_env_spaces(d, self.env, f"{type(self).__name__}.load_state_dict")
        self.memory.load_state_dict(d["memory"])  # checks shapes before the networks do
        self.nets.q.load_state_dict(d["q"])
        self.nets.target.load_state_dict(d["q_target"])
        self.optimizer.load_state_dict(d["optimizer"])
        self.num_updates = int(d["num_updates"])
        self._load_loop_state(d)
        self.memory.end_episode()  # multi-step returns must not run into the resumed episode

    @classmethod
    def from_checkpoint(
        cls, checkpoint: dict[str, Any], env: gym.Env | None = None, device: str | None = None
    ) -> DiscreteAgent:
        """Rebuild an agent from :meth:`state_dict` output (used by ``agents.load``). A
        checkpoint from before ``temperature_units`` keeps the units it was trained in."""
        config = checkpoint.get("config")
        if isinstance(config, dict) and "temperature_units" not in config:
            checkpoint = {**checkpoint, "config": {**config, "temperature_units": "scaled"}}
        return rebuild(cls, checkpoint, DiscreteAgentConfig.from_dict, env, device)
