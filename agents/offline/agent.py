"""Offline agents on a fixed dataset: STAR (Algorithm 2), IQL, TD3+BC and behaviour cloning.

One class holds the state (networks, optimisers, the dataset as tensors); the maths is in
:mod:`agents.offline.losses` and :mod:`agents.conservative`. ``kind`` selects the update:

* ``"iql"``: IQL's expectile critics and advantage-weighted policy extraction.
* ``"star"``: the same backbone, plus STAR's conservative ``Q_xi``/``V_xi`` (Eq. (9), in-sample
  soft maximum by Gumbel regression on the dataset's ``(s', a')``) whose advantage regularises
  the extracted policy (:func:`agents.offline.losses.star_advantage`).
* ``"td3bc"``: TD3 with a behaviour-cloning term in the actor loss.
* ``"bc"``: behaviour cloning (AWR with unit weights).

Example:
    >>> import numpy as np
    >>> from agents.offline.data import from_arrays
    >>> ds = from_arrays(np.zeros((50, 3)), np.zeros((50, 1)), np.zeros(50),
    ...                  np.zeros(50, bool), np.arange(50) % 25 == 24, env="Pendulum-v1")
    >>> agent = OfflineAgent(ds, "star", OfflineConfig(hidden_sizes=(16,), batch_size=8))
    >>> sorted(agent.update())[:2]
    ['actor_loss', 'awr_weight']
    >>> agent.predict(np.zeros(3, np.float32)).shape
    (1,)
"""

from __future__ import annotations

import copy
import os
from dataclasses import asdict, dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from agents.common.networks import DeterministicActor, TwinQ, ValueNet, seeded_init
from agents.common.targets import polyak_update
from agents.conservative import (
    ConservativeNets,
    STARConfig,
    conservative_q_loss,
    gumbel_value_loss,
)
from agents.offline.data import OfflineDataset
from agents.offline.losses import (
    IQLNets,
    awr_actor_loss,
    awr_weights,
    iql_advantage,
    iql_q_loss,
    iql_value_loss,
    star_advantage,
    td3bc_actor_loss,
    td3bc_critic_loss,
)
from agents.offline.networks import GaussianActor
from pbrl_gym.errors import ConfigError, SpaceError
from pbrl_gym.spaces import FeatureEncoder

__all__ = ["KINDS", "OfflineConfig", "OfflineAgent"]

KINDS = ("star", "iql", "td3bc", "bc")


@dataclass(frozen=True)
class OfflineConfig:
    """Hyper-parameters of the offline agents (IQL's and TD3+BC's published defaults; the
    actor's learning rate is constant, without IQL's cosine decay)."""

    hidden_sizes: tuple[int, ...] = (256, 256)
    """Hidden widths of every actor, critic and value network."""
    batch_size: int = 256
    """Transitions per gradient step."""
    lr: float = 3e-4
    """Adam learning rate of the actor, critics and value network (STAR's conservative critic
    Q_xi, V_xi uses its own, ``star.lr``)."""
    gamma: float = 0.99
    """Discount factor."""
    tau: float = 0.005
    """Polyak rate of the target critics."""
    expectile: float = 0.7
    """IQL's expectile of V(s) over the dataset's actions (0.5: the mean, -> 1: the maximum)."""
    temperature: float = 3.0
    """Inverse temperature of advantage-weighted regression, weights exp(temperature * A)."""
    max_weight: float = 100.0
    """Cap of the AWR weights."""
    td3bc_alpha: float = 2.5
    """TD3+BC's alpha: the Q term's weight is alpha / mean |Q|."""
    policy_noise: float = 0.2
    """TD3+BC target policy smoothing noise (normalised action units)."""
    noise_clip: float = 0.5
    """Clip of the smoothing noise."""
    policy_delay: int = 2
    """TD3+BC critic steps per actor step."""
    normalize_obs: bool = True
    """Standardise observations by the dataset's mean and std (TD3+BC's)."""
    star: STARConfig = field(default_factory=STARConfig)
    """STAR's conservative critic: beta of the in-sample soft maximum (Eq. (8)), applied to the
    rewards as given (``train_offline`` scales them once per dataset to a fixed return span, so
    ``beta_units`` is not read), and eta of the policy regulariser (Eq. (10)); its hidden_sizes,
    lr and tau are used, its batch_size is this config's."""

    def __post_init__(self) -> None:
        if not 0.0 < self.expectile < 1.0:
            raise ConfigError(f"OfflineConfig.expectile={self.expectile}: expected in (0, 1).")
        if self.batch_size < 1 or self.policy_delay < 1 or self.lr <= 0:
            raise ConfigError(
                "OfflineConfig: expected batch_size >= 1, policy_delay >= 1 and lr > 0; got "
                f"{self.batch_size}, {self.policy_delay}, {self.lr}."
            )
        if self.temperature < 0 or self.max_weight <= 0:
            raise ConfigError(
                f"OfflineConfig: expected temperature >= 0 and max_weight > 0; got "
                f"{self.temperature}, {self.max_weight}."
            )

    def to_dict(self) -> dict[str, Any]:
        """Plain values (for ``config.json``)."""
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> OfflineConfig:
        """Inverse of :meth:`to_dict`."""
        d = dict(d)
        star = d.pop("star", {})
        star = STARConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in star.items()})
        d["hidden_sizes"] = tuple(d.get("hidden_sizes", cls.hidden_sizes))
        return cls(star=star, **d)


class OfflineAgent:
    """Networks, optimisers and the dataset tensors of one offline run.

    Args:
        dataset: The transitions to learn from.
        kind: One of :data:`KINDS`.
        config: Hyper-parameters.
        rewards: ``(N,)`` rewards to learn from (default: the dataset's own, "true" reward).
        seed: Seed of initial weights and batch sampling.
        device: Torch device.
    """

    def __init__(
        self,
        dataset: OfflineDataset,
        kind: str,
        config: OfflineConfig | None = None,
        rewards: np.ndarray | None = None,
        seed: int = 0,
        device: str | torch.device = "cpu",
    ) -> None:
        if kind not in KINDS:
            raise ConfigError(f"OfflineAgent kind={kind!r}: expected one of {KINDS}.")
        space = dataset.action_space
        if not (np.isfinite(space.low).all() and np.isfinite(space.high).all()):
            raise SpaceError(
                f"OfflineAgent needs a bounded Box action space; got {space!r}. Clip the "
                "actions to finite bounds first."
            )
        self.kind, self.cfg, self.device = kind, config or OfflineConfig(), torch.device(device)
        self.observation_space, self.action_space = dataset.observation_space, space
        self.encoder = FeatureEncoder(dataset.observation_space, space)
        self.low = space.low.reshape(-1).astype(np.float32)
        self.high = space.high.reshape(-1).astype(np.float32)
        obs, nxt = dataset.observations, dataset.next_observations
        if self.cfg.normalize_obs:
            self.obs_mean = obs.mean(0).astype(np.float32)
            self.obs_std = (obs.std(0) + 1e-3).astype(np.float32)
        else:
            self.obs_mean = np.zeros(obs.shape[1], np.float32)
            self.obs_std = np.ones(obs.shape[1], np.float32)
        r = dataset.rewards if rewards is None else np.asarray(rewards, np.float32)
        t = lambda x: torch.as_tensor(x, dtype=torch.float32, device=self.device)  # noqa: E731
        self.data = {
            "obs": t(self._norm_obs(obs)),
            "act": t(self._norm_act(dataset.actions)),
            "reward": t(r),
            "next_obs": t(self._norm_obs(nxt)),
            "next_act": t(self._norm_act(dataset.next_actions)),
            "next_valid": t(dataset.next_valid),
            "terminated": t(dataset.terminations),
        }
        self._build(obs.shape[1], self.low.shape[0], seed)
        self.num_updates = 0

    # ------------------------------------------------------------------ set-up
    def _build(self, obs_dim: int, act_dim: int, seed: int) -> None:
        cfg, dev = self.cfg, self.device
        self.rng = np.random.default_rng(seed)
        self.generator = torch.Generator().manual_seed(seed)  # on the CPU: resumable anywhere
        with seeded_init(seed):
            if self.kind == "td3bc":
                self.actor = DeterministicActor(obs_dim, act_dim, cfg.hidden_sizes).to(dev)
                self.actor_target = copy.deepcopy(self.actor).requires_grad_(False)
            else:
                self.actor = GaussianActor(obs_dim, act_dim, cfg.hidden_sizes).to(dev)
            q = TwinQ(obs_dim, act_dim, cfg.hidden_sizes).to(dev)
            self.iql = IQLNets(q, copy.deepcopy(q).requires_grad_(False), ValueNet(
                obs_dim, cfg.hidden_sizes).to(dev))  # fmt: skip
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=cfg.lr)
        self.q_opt = torch.optim.Adam(self.iql.q.parameters(), lr=cfg.lr)
        self.v_opt = torch.optim.Adam(self.iql.v.parameters(), lr=cfg.lr)
        self.xi: ConservativeNets | None = None
        if self.kind == "star":
            s = cfg.star
            with seeded_init(seed + 7919):
                qx = TwinQ(obs_dim, act_dim, s.hidden_sizes).q1.to(dev)
                vx = ValueNet(obs_dim, s.hidden_sizes).to(dev)
            self.xi = ConservativeNets(qx, copy.deepcopy(qx).requires_grad_(False), vx)
            self.xi_q_opt = torch.optim.Adam(qx.parameters(), lr=s.lr)
            self.xi_v_opt = torch.optim.Adam(vx.parameters(), lr=s.lr)

    def _norm_obs(self, obs: np.ndarray) -> np.ndarray:
        return (obs - self.obs_mean) / self.obs_std

    def _norm_act(self, act: np.ndarray) -> np.ndarray:
        a = 2.0 * (act - self.low) / (self.high - self.low) - 1.0
        return np.clip(a, -1.0, 1.0).astype(np.float32)

    # ------------------------------------------------------------------ learning
    def sample(self) -> dict[str, torch.Tensor]:
        """A uniform batch of ``batch_size`` transitions."""
        n = self.data["reward"].shape[0]
        idx = torch.as_tensor(self.rng.integers(0, n, self.cfg.batch_size), device=self.device)
        return {k: v[idx] for k, v in self.data.items()}

    @staticmethod
    def _step(opt: torch.optim.Optimizer, loss: torch.Tensor) -> None:
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()

    def update(self, batch: dict[str, torch.Tensor] | None = None) -> dict[str, float]:
        """One gradient step of every network of ``kind`` on ``batch`` (default: a fresh one)."""
        b = self.sample() if batch is None else batch
        cfg, info = self.cfg, {}
        if self.kind == "td3bc":
            info = self._td3bc_update(b)
        elif self.kind == "bc":
            ones = torch.ones_like(b["reward"])
            loss, info = awr_actor_loss(b, self.actor, ones)
            self._step(self.actor_opt, loss)
        else:
            v_loss, info = iql_value_loss(b, self.iql, cfg.expectile)
            self._step(self.v_opt, v_loss)
            adv = iql_advantage(b, self.iql)
            if self.xi is not None:
                info |= self._xi_update(b)
                with torch.no_grad():
                    q_xi, v_xi = self.xi.q(b["obs"], b["act"]), self.xi.v(b["obs"])
                adv = star_advantage(adv, q_xi, v_xi, cfg.star.eta)
            loss, a_info = awr_actor_loss(b, self.actor, awr_weights(adv, cfg.temperature,
                                                                      cfg.max_weight))  # fmt: skip
            self._step(self.actor_opt, loss)
            q_loss, q_info = iql_q_loss(b, self.iql, cfg.gamma)
            self._step(self.q_opt, q_loss)
            polyak_update(self.iql.q_target, self.iql.q, cfg.tau)
            info |= a_info | q_info
        self.num_updates += 1
        return info

    def _xi_update(self, b: dict[str, torch.Tensor]) -> dict[str, float]:
        """``V_xi`` by Gumbel regression on ``Q_xi_target(s', a')``, then ``Q_xi`` by Eq. (9)."""
        assert self.xi is not None
        s = self.cfg.star
        v_loss, info = gumbel_value_loss(b, self.xi, s)
        self._step(self.xi_v_opt, v_loss)
        q_loss, q_info = conservative_q_loss(b, self.xi, s, self.cfg.gamma)
        self._step(self.xi_q_opt, q_loss)
        polyak_update(self.xi.q_target, self.xi.q, s.tau)
        return {f"xi/{k}": v for k, v in (info | q_info).items()}

    def _td3bc_update(self, b: dict[str, torch.Tensor]) -> dict[str, float]:
        cfg = self.cfg
        q_loss, info = td3bc_critic_loss(
            b, self.iql.q, self.iql.q_target, self.actor_target, cfg.gamma, cfg.policy_noise,
            cfg.noise_clip, self.generator,
        )  # fmt: skip
        self._step(self.q_opt, q_loss)
        if self.num_updates % cfg.policy_delay == 0:
            loss, a_info = td3bc_actor_loss(b, self.iql.q, self.actor, cfg.td3bc_alpha)
            self._step(self.actor_opt, loss)
            polyak_update(self.iql.q_target, self.iql.q, cfg.tau)
            polyak_update(self.actor_target, self.actor, cfg.tau)
            info |= a_info
        return info

    # ------------------------------------------------------------------ acting
    @torch.no_grad()
    def predict(self, obs: Any, deterministic: bool = True) -> np.ndarray:
        """The env action for one raw observation (the policy's mean action)."""
        feat = self._norm_obs(self.encoder.encode_one_obs(obs))
        a = self.actor(torch.as_tensor(feat, dtype=torch.float32, device=self.device)[None])
        a = a[0].cpu().numpy()
        env_a = self.low + 0.5 * (a + 1.0) * (self.high - self.low)
        return env_a.reshape(self.action_space.shape).astype(self.action_space.dtype)

    # ------------------------------------------------------------------ persistence
    def state_dict(self) -> dict[str, Any]:
        """Everything :meth:`load_policy` needs to act, plus the critics."""
        nets = {"actor": self.actor.state_dict(), "q": self.iql.q.state_dict()}
        nets["v"] = self.iql.v.state_dict()
        if self.xi is not None:
            nets |= {"xi_q": self.xi.q.state_dict(), "xi_v": self.xi.v.state_dict()}
        return {
            "algo": f"offline-{self.kind}",
            "kind": self.kind,
            "config": self.cfg.to_dict(),
            "observation_space": self.observation_space,
            "action_space": self.action_space,
            "obs_mean": self.obs_mean,
            "obs_std": self.obs_std,
            "num_updates": self.num_updates,
            "nets": nets,
        }

    def training_state(self) -> dict[str, Any]:
        """What training from here on needs beyond :meth:`state_dict`: the target networks,
        the optimisers' moments and the batch and noise generators' states."""
        nets = {"q_target": self.iql.q_target.state_dict()}
        opts = {"actor": self.actor_opt, "q": self.q_opt, "v": self.v_opt}
        if self.kind == "td3bc":
            nets["actor_target"] = self.actor_target.state_dict()
        if self.xi is not None:
            nets["xi_q_target"] = self.xi.q_target.state_dict()
            opts |= {"xi_q": self.xi_q_opt, "xi_v": self.xi_v_opt}
        return {
            "nets": nets,
            "optimizers": {k: o.state_dict() for k, o in opts.items()},
            "rng": self.rng.bit_generator.state,
            "generator": self.generator.get_state(),
        }

    def load_state(self, state: dict[str, Any], training: dict[str, Any]) -> None:
        """Restore :meth:`state_dict` ``state`` and :meth:`training_state` ``training`` into this
        agent (built on the same dataset, kind and config), so that training goes on exactly
        where they were taken."""
        nets = state["nets"] | training["nets"]
        self.actor.load_state_dict(nets["actor"])
        self.iql.q.load_state_dict(nets["q"])
        self.iql.v.load_state_dict(nets["v"])
        self.iql.q_target.load_state_dict(nets["q_target"])
        opts = {"actor": self.actor_opt, "q": self.q_opt, "v": self.v_opt}
        if self.kind == "td3bc":
            self.actor_target.load_state_dict(nets["actor_target"])
        if self.xi is not None:
            self.xi.q.load_state_dict(nets["xi_q"])
            self.xi.v.load_state_dict(nets["xi_v"])
            self.xi.q_target.load_state_dict(nets["xi_q_target"])
            opts |= {"xi_q": self.xi_q_opt, "xi_v": self.xi_v_opt}
        for name, opt in opts.items():
            opt.load_state_dict(training["optimizers"][name])
        self.rng.bit_generator.state = training["rng"]
        self.generator.set_state(training["generator"])
        self.num_updates = int(state["num_updates"])

    def save(self, path: str | os.PathLike[str]) -> None:
        """``torch.save`` of :meth:`state_dict`."""
        torch.save(self.state_dict(), os.fspath(path))

    @classmethod
    def load_policy(cls, path: str | os.PathLike[str]) -> OfflineAgent:
        """An agent that can :meth:`predict` from a saved checkpoint (no dataset attached).

        Only open checkpoints you trust (``torch.load(weights_only=False)``).
        """
        d = torch.load(os.fspath(path), map_location="cpu", weights_only=False)
        obs_space: gym.Space = d["observation_space"]
        act_space: gym.spaces.Box = d["action_space"]
        enc = FeatureEncoder(obs_space, act_space)
        agent = cls.__new__(cls)
        agent.kind, agent.cfg = d["kind"], OfflineConfig.from_dict(d["config"])
        agent.device = torch.device("cpu")
        agent.observation_space, agent.action_space, agent.encoder = obs_space, act_space, enc
        agent.low = act_space.low.reshape(-1).astype(np.float32)
        agent.high = act_space.high.reshape(-1).astype(np.float32)
        agent.obs_mean, agent.obs_std = d["obs_mean"], d["obs_std"]
        agent._build(enc.obs_dim, enc.act_dim, 0)
        agent.actor.load_state_dict(d["nets"]["actor"])
        agent.iql.q.load_state_dict(d["nets"]["q"])
        agent.iql.v.load_state_dict(d["nets"]["v"])
        agent.num_updates, agent.data = int(d["num_updates"]), {}
        return agent
