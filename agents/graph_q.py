"""Replay memory as a directed graph and the conservative value iteration of STAR (Eq. (11)).

Appendix A.2 of the STAR paper: each vertex is an observation, keyed by a hash of its bytes
(O(1) lookup), holding the in-sample action set dA(s) and Q-hat(s, .); each edge
``s -a-> s'`` counts N(s, a, s') and shares the reward r-hat(s, a) of its state-action pair.
A new edge starts at N = 1, a repeated one increments N. Value iteration (Eq. (11)) backs up

    Q-hat(s, a) <- sum_s' p-hat(s' | s, a) [r-hat(s, a) + gamma * max_{a' in dA(s')} Q-hat(s', a')]

with p-hat from the counts, so no action outside the data is ever queried (the in-sample max of
Theorem 4.1). Terminal transitions do not bootstrap.

A successor in which no action was recorded (typically the last observation of a truncated
episode: a time limit is not an end, that state is only unexplored) has an empty dA(s'). It is
valued at the floor ``V_lo = min(r_min, 0) / (1 - gamma)`` (:attr:`TransitionGraph.floor_value`,
``r_min`` the smallest stored r-hat): earning the worst recorded reward forever. Lemma B.4's
bound ``Q-hat <= Q*`` needs ``max_{dA(s')} Q-hat(s', .) <= V*(s')`` at every successor, and
``V_lo <= V*(s')`` holds whenever the rewards reachable from ``s'`` are at least
``min(r_min, 0)``, whatever their sign; a fixed 0 holds only for non-negative rewards (with
Sokoban's learned step cost it made actions into time-out states pi-hat's favourites). Once an
action is recorded in ``s'`` it bootstraps from its in-sample max. ``r_min`` is recomputed at
every relabel and lowered by every added reward in between. A new pair starts at the paper's
Q-hat = 0 until its first backup (the agents back up each episode at its end, so only the pairs
of the running episode hold it); the bound is one of the fixed point, as in Theorem 4.1.

The memory keeps the ``capacity`` most recent transitions (evicting the oldest updates counts,
edges, dA(s) and vertices). :meth:`TransitionGraph.update_recent` sweeps the last ``n``
transitions newest first (at every episode end); :meth:`TransitionGraph.update` continues a
backward sweep over the whole memory, ``batch_size`` transitions per call (Table 8b: 32).
Checkpoints: :mod:`agents.graph_q_state`.

Example:
    >>> import numpy as np
    >>> g = TransitionGraph(obs_shape=(1,), obs_dtype=np.float32, num_actions=2,
    ...                     cfg=GraphQConfig(gamma=0.5))
    >>> _ = g.add(np.array([0.0]), 0, 1.0, np.array([1.0]), terminated=False)
    >>> _ = g.add(np.array([1.0]), 1, 2.0, np.array([2.0]), terminated=True)
    >>> g.value_iteration()["sweeps"] > 0
    True
    >>> q, mask = g.lookup(np.array([0.0]))
    >>> float(q[0]), mask.tolist()
    (2.0, [True, False])
"""

from __future__ import annotations

import hashlib
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from agents.common.targets import n_step_walk
from pbrl_gym.errors import ConfigError

__all__ = ["GraphQConfig", "TransitionGraph"]


@dataclass(frozen=True)
class GraphQConfig:
    """Configuration of the graph memory and its conservative Q-hat."""

    capacity: int = 1_000_000
    """Transitions kept; the oldest is evicted beyond it (Table 8b: 1e6)."""
    gamma: float = 0.99
    """Discount of the value iteration (Table 8a: 0.99)."""
    batch_size: int = 32
    """Transitions whose source vertex one ``update()`` call backs up (Table 8b: 32)."""

    def __post_init__(self) -> None:
        if self.capacity < 1:
            raise ConfigError(f"GraphQConfig: expected capacity >= 1, got {self.capacity}.")
        if not 0.0 <= self.gamma < 1.0:
            raise ConfigError(f"GraphQConfig: expected 0 <= gamma < 1, got {self.gamma}.")
        if self.batch_size < 1:
            raise ConfigError(f"GraphQConfig: expected batch_size >= 1, got {self.batch_size}.")


class TransitionGraph:
    """Replay memory of transitions stored as a graph with an in-sample Q-hat per vertex.

    Args:
        obs_shape: Shape of one raw observation (``()`` for a Discrete observation).
        obs_dtype: Dtype observations are stored and hashed in.
        num_actions: Size of the Discrete action space.
        cfg: Capacity, discount and batch size.

    Example:
        >>> import numpy as np
        >>> g = TransitionGraph((), np.int64, num_actions=4)
        >>> _ = g.add(np.int64(3), 1, -1.0, np.int64(4), terminated=False)
        >>> len(g), g.num_vertices
        (1, 2)
    """

    def __init__(
        self,
        obs_shape: tuple[int, ...],
        obs_dtype: Any,
        num_actions: int,
        cfg: GraphQConfig | None = None,
    ) -> None:
        if num_actions < 1:
            raise ConfigError(f"TransitionGraph: expected num_actions >= 1, got {num_actions}.")
        self.cfg = cfg or GraphQConfig()
        self.obs_shape = tuple(obs_shape)
        self.obs_dtype = np.dtype(obs_dtype)
        self.num_actions = int(num_actions)
        cap = self.cfg.capacity
        # transition ring
        self.src = np.zeros(cap, np.int64)
        self.act = np.zeros(cap, np.int64)
        self.dst = np.zeros(cap, np.int64)
        self.terminated = np.zeros(cap, bool)
        self.episode_end = np.zeros(cap, bool)  # terminated or truncated: no successor
        self.transition_reward = np.zeros(cap, np.float32)
        self.pos = 0
        self.size = 0
        self._cursor = -1  # ring index the backward sweep of update() visits next
        self._swept = 0  # transitions visited by the current backward sweep
        # vertex table (grown on demand)
        self._alloc = 0
        self._grow(min(1024, 2 * cap + 1))
        self._ids: dict[bytes, int] = {}
        self._free: list[int] = []
        self._refs: list[int] = []
        self._vmax: list[float] = []
        self._edges: list[dict[int, dict[tuple[int, bool], int]]] = []
        self._r_min = float("inf")  # r-hat's minimum: set by relabel, lowered by add

    # ----------------------------------------------------------------- storage
    def _grow(self, n: int) -> None:
        old = self._alloc
        obs = np.zeros((n, *self.obs_shape), self.obs_dtype)
        q = np.zeros((n, self.num_actions), np.float64)
        mask = np.zeros((n, self.num_actions), bool)
        rew = np.zeros((n, self.num_actions), np.float32)
        if old:
            obs[:old], q[:old], mask[:old], rew[:old] = self.obs, self.q, self.mask, self.reward
        self.obs, self.q, self.mask, self.reward = obs, q, mask, rew
        self._alloc = n

    def _key(self, obs: np.ndarray) -> bytes:
        return hashlib.blake2b(obs.tobytes(), digest_size=16).digest()

    def _vertex(self, obs: Any) -> int:
        arr = np.asarray(obs, self.obs_dtype)
        if arr.shape != self.obs_shape:
            raise ConfigError(
                f"TransitionGraph.add: expected observations of shape {self.obs_shape}, "
                f"got {arr.shape}."
            )
        key = self._key(arr)
        vid = self._ids.get(key)
        if vid is not None:
            return vid
        if self._free:
            vid = self._free.pop()
        else:
            vid = len(self._refs)
            if vid >= self._alloc:
                self._grow(2 * self._alloc)
            self._refs.append(0)
            self._vmax.append(0.0)
            self._edges.append({})
        self._ids[key] = vid
        self.obs[vid] = arr
        return vid

    def _release(self, vid: int) -> None:
        self._refs[vid] -= 1
        if self._refs[vid] == 0:
            del self._ids[self._key(self.obs[vid])]
            self._free.append(vid)
            self.q[vid] = 0.0
            self.mask[vid] = False
            self.reward[vid] = 0.0
            self._vmax[vid] = 0.0
            self._edges[vid] = {}

    def _evict(self, i: int) -> None:
        s, a, d, term = (
            int(self.src[i]),
            int(self.act[i]),
            int(self.dst[i]),
            bool(self.terminated[i]),
        )
        succ = self._edges[s][a]
        succ[(d, term)] -= 1
        if succ[(d, term)] == 0:
            del succ[(d, term)]
            if not succ:
                del self._edges[s][a]
                self.mask[s, a] = False
                self.q[s, a] = 0.0
                acts = self._edges[s]
                self._vmax[s] = max((float(self.q[s, b]) for b in acts), default=0.0)
        self._release(s)
        self._release(d)

    def __len__(self) -> int:
        return self.size

    @property
    def num_vertices(self) -> int:
        """Number of distinct observations referenced by stored transitions."""
        return len(self._ids)

    @property
    def num_edges(self) -> int:
        """Number of distinct ``(s, a, s', terminated)`` edges."""
        return sum(len(succ) for edges in self._edges for succ in edges.values())

    @property
    def floor_value(self) -> float:
        """``V_lo = min(r_min, 0) / (1 - gamma)``: the value of a successor in which no action
        was recorded (see the module docstring); 0 while the memory is empty."""
        return min(float(self._r_min), 0.0) / (1.0 - self.cfg.gamma)

    def add(
        self,
        obs: Any,
        action: int,
        reward: float,
        next_obs: Any,
        *,
        terminated: bool,
        truncated: bool = False,
    ) -> int:
        """Insert a transition ``s -a-> s'`` with reward r-hat(s, a).

        The reward overwrites r-hat(s, a) (the newest label of the pair wins). A new edge gets
        N = 1 and, when ``a`` is new in dA(s), Q-hat(s, a) = 0 (Appendix A.2) until its first
        backup; a repeated one gets N += 1.

        Args:
            obs: Raw observation ``s`` of shape ``obs_shape``.
            action: Action index in ``[0, num_actions)``.
            reward: r-hat(s, a).
            next_obs: Raw observation ``s'``.
            terminated: Whether ``s'`` is terminal (no bootstrapping); pass ``False`` for a
                truncated step.
            truncated: Whether the episode was cut off after this step (it bootstraps, but
                multi-step returns of :meth:`sample` stop here).

        Returns:
            The ring index the transition was written to.
        """
        a = int(action)
        if not 0 <= a < self.num_actions:
            raise ConfigError(
                f"TransitionGraph.add: expected an action in [0, {self.num_actions}), "
                f"got {action!r}."
            )
        i = self.pos
        if self.size == self.cfg.capacity:
            self._evict(i)
        s = self._vertex(obs)
        self._refs[s] += 1
        d = self._vertex(next_obs)
        self._refs[d] += 1
        term = bool(terminated)
        self._r_min = min(self._r_min, float(reward))
        acts = self._edges[s]
        if a not in acts:
            acts[a] = {}
            self.mask[s, a] = True
            self.q[s, a] = 0.0
            self._vmax[s] = 0.0 if len(acts) == 1 else max(self._vmax[s], 0.0)
        succ = acts[a]
        succ[(d, term)] = succ.get((d, term), 0) + 1
        self.reward[s, a] = reward
        self.transition_reward[i] = reward
        self.src[i], self.act[i], self.dst[i], self.terminated[i] = s, a, d, term
        self.episode_end[i] = term or bool(truncated)
        self.pos = (i + 1) % self.cfg.capacity
        self.size = min(self.size + 1, self.cfg.capacity)
        return i

    def end_episode(self) -> None:
        """Mark the newest transition as its episode's last (the next one starts a new episode
        though it was not terminal or truncated, e.g. after resuming from a checkpoint)."""
        if self.size:
            self.episode_end[(self.pos - 1) % self.cfg.capacity] = True

    # ----------------------------------------------------------- Eq. (11)
    def _backup(self, s: int, floor: float) -> float:
        """Apply Eq. (11) to every in-sample action of vertex ``s``, valuing successors without
        a recorded action at ``floor``; returns the largest change."""
        gamma, vmax, q, rew, edges = self.cfg.gamma, self._vmax, self.q, self.reward, self._edges
        change = 0.0
        best = -np.inf
        for a, succ in edges[s].items():
            total, acc = 0, 0.0
            for (d, term), n in succ.items():
                total += n
                if not term:
                    acc += n * (vmax[d] if edges[d] else floor)
            new = float(rew[s, a]) + gamma * acc / total
            change = max(change, abs(new - q[s, a]))
            q[s, a] = new
            best = max(best, new)
        if best > -np.inf:
            vmax[s] = best
        return change

    def _sweep(self, idx: np.ndarray) -> float:
        """Back up the source vertices of the transitions at ring indices ``idx``, in order."""
        change, seen, floor = 0.0, set(), self.floor_value
        for s in self.src[idx].tolist():
            if s not in seen:
                seen.add(s)
                change = max(change, self._backup(s, floor))
        return change

    def _newest(self, n: int) -> np.ndarray:
        return (self.pos - 1 - np.arange(n)) % self.cfg.capacity

    def update(self, batch_size: int | None = None) -> dict[str, float]:
        """Continue the backward sweep over the memory by ``batch_size`` transitions.

        Each call backs up the source vertices of the next ``batch_size`` transitions, going from
        the newest towards the oldest; once the sweep has visited as many transitions as the
        memory holds, it restarts at the newest.

        Returns:
            ``{"graph/max_change": largest |delta Q-hat|}``.
        """
        if self.size == 0:
            return {"graph/max_change": 0.0}
        if self._swept >= self.size or self._cursor < 0:
            self._cursor, self._swept = self.pos - 1, 0
        b = min(batch_size or self.cfg.batch_size, self.size - self._swept)
        idx = (self._cursor - np.arange(b)) % self.cfg.capacity
        self._cursor, self._swept = int((self._cursor - b) % self.cfg.capacity), self._swept + b
        return {"graph/max_change": self._sweep(idx)}

    def update_recent(self, n: int) -> dict[str, float]:
        """Back up the sources of the ``n`` newest transitions, newest first (episode end)."""
        n = min(n, self.size)
        return {"graph/max_change": self._sweep(self._newest(n)) if n else 0.0}

    def value_iteration(self, tol: float = 1e-10, max_sweeps: int = 10_000) -> dict[str, float]:
        """Repeat full backward sweeps of Eq. (11) until no Q-hat changes by more than ``tol``.

        Returns:
            ``{"sweeps": sweeps done, "graph/max_change": change of the last sweep}``.
        """
        change = 0.0
        for sweep in range(1, max_sweeps + 1):
            change = self._sweep(self._newest(self.size)) if self.size else 0.0
            if change <= tol:
                return {"sweeps": float(sweep), "graph/max_change": change}
        return {"sweeps": float(max_sweeps), "graph/max_change": change}

    # ----------------------------------------------------------- reading
    def lookup(self, obs: Any) -> tuple[np.ndarray, np.ndarray] | None:
        """Q-hat(s, .) and the dA(s) mask of an observation, or ``None`` if it is not stored.

        Returns:
            ``(q (num_actions,), mask (num_actions,) bool)``; Q-hat is 0 outside the mask.
        """
        vid = self._ids.get(self._key(np.asarray(obs, self.obs_dtype)))
        if vid is None:
            return None
        return self.q[vid].copy(), self.mask[vid].copy()

    def sample(
        self, batch_size: int, rng: np.random.Generator, n_step: int = 1
    ) -> dict[str, np.ndarray]:
        """A uniform batch of stored transitions with the Q-hat and dA of their source.

        With ``n_step > 1`` each sampled transition ``s_t -a_t->`` is extended along its
        episode to ``k = min(n_step, steps left in the stored episode)`` steps:
        ``reward = sum_{j<k} gamma^j r_{t+j}``, ``next_obs = s_{t+k}``, ``discount = gamma^k``,
        ``terminated`` that of step ``t+k-1``. The extension stops at a terminal or truncated
        step and at the newest stored transition (an unfinished episode).

        Args:
            batch_size: Transitions to draw (with replacement).
            rng: Source of the indices.
            n_step: Steps of the returned return (1: one-step transitions).

        Returns:
            ``obs (B, *obs_shape)``, ``act (B,)`` int64, ``reward (B,)`` float32 (the stored
            rewards, i.e. r-hat(s, a) after a relabel), ``next_obs (B, *obs_shape)``,
            ``terminated (B,)`` bool, ``discount (B,)`` float32 (gamma^k), ``qhat (B, A)``
            float32, ``mask (B, A)`` bool (dA(s)).
        """
        if self.size == 0:
            raise ConfigError("TransitionGraph.sample: the memory is empty; add transitions first.")
        if int(n_step) < 1:
            raise ConfigError(f"TransitionGraph.sample: expected n_step >= 1, got {n_step}.")
        idx = rng.integers(0, self.size, size=batch_size)
        s, a = self.src[idx], self.act[idx]
        newest = (self.pos - 1) % self.cfg.capacity
        reward, last, discount = n_step_walk(
            idx, self.transition_reward, lambda i: ~self.episode_end[i] & (i != newest),
            n_step, self.cfg.gamma, self.cfg.capacity,
        )  # fmt: skip
        return {
            "obs": self.obs[s],
            "act": a,
            "reward": reward,
            "next_obs": self.obs[self.dst[last]],
            "terminated": self.terminated[last],
            "discount": discount,
            "qhat": self.q[s].astype(np.float32),
            "mask": self.mask[s],
        }

    # ----------------------------------------------------------- relabelling
    def relabel(
        self, reward_fn: Callable[[np.ndarray, np.ndarray], np.ndarray], chunk: int = 65_536
    ) -> dict[str, float]:
        """Recompute r-hat(s, a) of every stored state-action pair (shared by its edges).

        Every stored transition's reward is set to the r-hat of its pair as well.

        Args:
            reward_fn: Maps raw ``obs (M, *obs_shape)`` and ``act (M,)`` to rewards ``(M,)``,
                e.g. ``PreferenceEnv.reward_model.relabel``.
            chunk: Pairs per call of ``reward_fn``.

        Returns:
            ``{"graph/relabel_pairs": pairs, "graph/relabel_s": seconds}``.
        """
        start = time.perf_counter()
        n = len(self._refs)
        vids, acts = np.nonzero(self.mask[:n])
        for lo in range(0, len(vids), chunk):
            v, a = vids[lo : lo + chunk], acts[lo : lo + chunk]
            r = np.asarray(reward_fn(self.obs[v], a), np.float32).reshape(-1)
            if r.shape != v.shape:
                raise ConfigError(
                    f"TransitionGraph.relabel: reward_fn returned {r.shape[0]} rewards for "
                    f"{v.shape[0]} state-action pairs; expected one per pair."
                )
            self.reward[v, a] = r
        self._r_min = float(self.reward[vids, acts].min()) if len(vids) else np.inf
        n = self.size
        self.transition_reward[:n] = self.reward[self.src[:n], self.act[:n]]
        return {
            "graph/relabel_pairs": float(len(vids)),
            "graph/relabel_s": time.perf_counter() - start,
        }

    def scale_rewards(self, factor: float) -> None:
        """Multiply every stored r-hat and Q-hat by ``factor > 0`` (a change of reward units).

        Q-hat scales with the rewards it was backed up from, so the greedy actions of Q-hat and
        the edges' counts are unchanged.
        """
        if not (factor > 0 and np.isfinite(factor)):
            raise ConfigError(
                f"TransitionGraph.scale_rewards: expected a finite factor > 0, got {factor!r}."
            )
        n = len(self._refs)
        self.reward[:n] *= np.float32(factor)
        self.q[:n] *= factor
        self._vmax = [v * factor for v in self._vmax]
        self._r_min *= factor
        self.transition_reward[: self.size] *= np.float32(factor)

    # ----------------------------------------------------------- checkpoints
    def state_dict(self) -> dict[str, Any]:
        """Vertex table and transition ring; edges and counts are rebuilt from the ring."""
        from agents.graph_q_state import graph_state

        return graph_state(self)

    def load_state_dict(self, d: dict[str, Any]) -> None:
        """Restore from :meth:`state_dict` (same capacity, observation shape and actions)."""
        from agents.graph_q_state import load_graph_state

        load_graph_state(self, d)
