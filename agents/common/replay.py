"""Replay buffer that keeps, with every transition, the next action actually taken.

STAR's conservative critic bootstraps only on in-distribution transitions
``(s, a, r, s', a')`` (Eq. (9) of the STAR paper), so the buffer links each transition to the
action the agent took next in the same episode. Where no such action exists (the step ended
the episode, by termination or truncation) ``next_valid`` is ``False``.

Example:
    >>> import numpy as np
    >>> buf = ReplayBuffer(obs_dim=2, act_dim=1, capacity=10)
    >>> _ = buf.add(np.zeros(2), [0.5], 1.0, np.ones(2), terminated=False, truncated=False)
    >>> _ = buf.add(np.ones(2), [-0.5], 0.0, np.ones(2), terminated=True, truncated=False)
    >>> buf.next_act[0], bool(buf.next_valid[0]), bool(buf.next_valid[1])
    (array([-0.5], dtype=float32), True, False)
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import torch

from agents.common.targets import n_step_walk
from pbrl_gym.errors import ConfigError

__all__ = ["ReplayBuffer"]

_FIELDS = (
    "obs", "act", "reward", "true_reward", "next_obs", "next_act", "next_valid", "terminated",
    "truncated",
)  # fmt: skip


class ReplayBuffer:
    """Circular buffer of transitions with the next action taken (``next_act``).

    Arrays (all length ``capacity``, the first ``size`` entries valid): ``obs``/``next_obs``
    ``(N, obs_dim)`` float32, ``act``/``next_act`` ``(N, act_dim)`` float32 in the agent's
    normalised action box, ``reward`` (the reward the critics train on, relabelled after every
    reward-model update), ``true_reward`` (kept for diagnostics only), ``next_valid``,
    ``terminated``, ``truncated`` (bool).

    Args:
        obs_dim: Observation size.
        act_dim: Action size.
        capacity: Maximum number of transitions; the oldest are overwritten.
    """

    def __init__(self, obs_dim: int, act_dim: int, capacity: int) -> None:
        if capacity < 1:
            raise ConfigError(f"ReplayBuffer(capacity={capacity}): expected a positive integer.")
        self.obs_dim, self.act_dim, self.capacity = obs_dim, act_dim, int(capacity)
        n = self.capacity
        self.obs = np.zeros((n, obs_dim), np.float32)
        self.next_obs = np.zeros((n, obs_dim), np.float32)
        self.act = np.zeros((n, act_dim), np.float32)
        self.next_act = np.zeros((n, act_dim), np.float32)
        self.reward = np.zeros(n, np.float32)
        self.true_reward = np.zeros(n, np.float32)
        self.next_valid = np.zeros(n, bool)
        self.terminated = np.zeros(n, bool)
        self.truncated = np.zeros(n, bool)
        self.pos = 0
        self.size = 0
        self._open = -1  # index of the last transition whose episode goes on, else -1

    def __len__(self) -> int:
        return self.size

    def add(
        self,
        obs: np.ndarray,
        act: np.ndarray,
        reward: float,
        next_obs: np.ndarray,
        *,
        terminated: bool,
        truncated: bool,
        true_reward: float = 0.0,
    ) -> int:
        """Store one transition and complete the previous one's ``next_act``.

        Transitions of one episode must be added in order; a transition that ended its episode
        (``terminated`` or ``truncated``) gets no next action.

        Returns:
            The index the transition was written to.
        """
        i = self.pos
        if self._open >= 0 and self._open != i:
            self.next_act[self._open] = act
            self.next_valid[self._open] = True
        self.obs[i], self.act[i], self.next_obs[i] = obs, act, next_obs
        self.reward[i], self.true_reward[i] = reward, true_reward
        self.terminated[i], self.truncated[i] = terminated, truncated
        self.next_valid[i] = False
        self._open = -1 if (terminated or truncated) else i
        self.pos = (i + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)
        return i

    def end_episode(self) -> None:
        """Mark the episode as cut (e.g. on resume) so the next ``add`` links to nothing."""
        self._open = -1

    def sample_indices(self, batch_size: int, rng: np.random.Generator) -> np.ndarray:
        """Uniform indices into the valid part of the buffer, ``(batch_size,)``."""
        if self.size == 0:
            raise ConfigError("ReplayBuffer.sample: the buffer is empty; add transitions first.")
        return rng.integers(0, self.size, size=batch_size)

    def sample(
        self,
        batch_size: int,
        rng: np.random.Generator,
        device: torch.device | str = "cpu",
        n_step: int = 1,
        gamma: float = 0.99,
    ) -> dict[str, torch.Tensor]:
        """A uniform batch as float tensors on ``device``.

        With ``n_step > 1`` each sampled transition ``s_t`` is extended along its episode to
        ``k = min(n_step, steps stored up to the episode's end)`` steps: ``reward`` becomes
        ``sum_{i<k} gamma^i r_{t+i}``, ``next_obs`` and ``terminated`` are those of step
        ``t+k-1``, and ``discount = gamma^k`` is added (the critics bootstrap with
        ``reward + discount (1 - terminated) V(next_obs)``). ``next_act``/``next_valid`` stay
        one-step (they serve STAR's in-distribution critic, which uses one-step batches).

        Returns:
            Dict with ``obs (B, obs_dim)``, ``act (B, act_dim)``, ``reward (B,)``,
            ``next_obs``, ``next_act``, ``next_valid (B,)``, ``terminated (B,)`` (float 0/1),
            ``idx`` (int64 indices) and, when ``n_step > 1``, ``discount (B,)``.
        """
        if int(n_step) < 1:
            raise ConfigError(f"ReplayBuffer.sample: expected n_step >= 1, got {n_step}.")
        idx = self.sample_indices(batch_size, rng)
        arrays = {
            k: getattr(self, k)[idx]
            for k in ("obs", "act", "reward", "next_obs", "next_act", "next_valid", "terminated")
        }
        if n_step > 1:
            reward, last, discount = self.n_step_returns(idx, int(n_step), gamma)
            arrays.update(
                reward=reward, next_obs=self.next_obs[last], terminated=self.terminated[last],
                discount=discount,
            )  # fmt: skip
        out = {k: torch.as_tensor(v, dtype=torch.float32, device=device) for k, v in arrays.items()}
        out["idx"] = torch.as_tensor(idx, device=device)
        return out

    def n_step_returns(
        self, idx: np.ndarray, n_step: int, gamma: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Discounted ``n_step`` reward sums from ``idx`` along each transition's episode.

        A transition's successor is the next slot when ``next_valid`` says it was taken in the
        same episode; the walk stops early at a terminal, truncated or latest transition.

        Returns:
            ``(reward (B,) float32, last (B,) indices of the final step, discount (B,) gamma^k)``.
        """
        return n_step_walk(
            idx, self.reward, lambda i: self.next_valid[i], n_step, gamma, self.capacity
        )

    def relabel(
        self, reward_fn: Callable[[np.ndarray, np.ndarray], np.ndarray], chunk: int = 4096
    ) -> None:
        """Overwrite every stored ``reward`` with ``reward_fn(obs, act)`` (PEBBLE's relabelling).

        Args:
            reward_fn: Maps ``obs (M, obs_dim)``, ``act (M, act_dim)`` to rewards ``(M,)``.
            chunk: Rows per call of ``reward_fn``.
        """
        for start in range(0, self.size, chunk):
            stop = min(start + chunk, self.size)
            r = np.asarray(reward_fn(self.obs[start:stop], self.act[start:stop]), np.float32)
            if r.shape != (stop - start,):
                raise ConfigError(
                    f"ReplayBuffer.relabel: reward_fn returned shape {r.shape}; "
                    f"expected ({stop - start},)."
                )
            self.reward[start:stop] = r

    def state_dict(self) -> dict[str, Any]:
        """Arrays of the valid part plus pointers, for checkpoints."""
        d: dict[str, Any] = {k: getattr(self, k)[: self.size].copy() for k in _FIELDS}
        d.update(pos=self.pos, size=self.size, open=self._open, capacity=self.capacity)
        return d

    def load_state_dict(self, d: dict[str, Any]) -> None:
        """Restore from :meth:`state_dict` (capacity must match)."""
        if d["capacity"] != self.capacity:
            raise ConfigError(
                f"ReplayBuffer.load_state_dict: checkpoint capacity {d['capacity']} != "
                f"buffer capacity {self.capacity}; build the agent with the saved config."
            )
        n = int(d["size"])
        for k in _FIELDS:
            getattr(self, k)[:n] = d[k]
        self.pos, self.size, self._open = int(d["pos"]), n, int(d["open"])
