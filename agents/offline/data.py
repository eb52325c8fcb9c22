"""Offline datasets: a Minari dataset or plain arrays, as flat transition arrays.

:class:`OfflineDataset` holds every transition of every episode back to back (episode ``e``
occupies ``episode_starts[e] : episode_starts[e] + episode_lengths[e]``), the observations
already encoded as float32 features by :class:`pbrl_gym.spaces.FeatureEncoder` (so Dict
observations such as AntMaze's are supported), the raw Box actions, the dataset's rewards
(the "true" reward of the scripted teachers and of the IQL / TD3+BC references) and, for the
in-sample targets of Eq. (9) of the STAR paper, the next action of each transition.

A flat index ``i`` of this layout is what label files refer to (:mod:`agents.offline.labels`).

Example:
    >>> import numpy as np, gymnasium as gym
    >>> ds = from_arrays(
    ...     observations=np.zeros((6, 3)), actions=np.zeros((6, 1)), rewards=np.ones(6),
    ...     terminations=np.zeros(6, bool), truncations=np.array([0, 0, 1, 0, 0, 1], bool),
    ...     env="Pendulum-v1")
    >>> ds.num_transitions, ds.episode_lengths.tolist()
    (6, [3, 3])
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from pbrl_gym.errors import ConfigError, SpaceError
from pbrl_gym.spaces import FeatureEncoder

__all__ = ["OfflineDataset", "from_arrays", "load_minari", "load_dataset"]


@dataclass(frozen=True)
class OfflineDataset:
    """Transitions of whole episodes, back to back (``N`` transitions, ``E`` episodes).

    Attributes:
        dataset_id: Name of the dataset (the Minari id, or the name given to :func:`from_arrays`).
        observations: ``(N, obs_dim)`` float32 encoded observations ``s_t``.
        next_observations: ``(N, obs_dim)`` float32 encoded ``s_{t+1}``.
        actions: ``(N, act_dim)`` float32 raw (env-scale) actions ``a_t``.
        next_actions: ``(N, act_dim)`` float32 ``a_{t+1}`` of the same episode (zeros after its
            last step; see ``next_valid``).
        next_valid: ``(N,)`` float32, 1 where ``a_{t+1}`` exists in the dataset.
        rewards: ``(N,)`` float32 rewards recorded in the dataset.
        terminations: ``(N,)`` float32, 1 where ``s_{t+1}`` is terminal.
        truncations: ``(N,)`` float32, 1 where the episode was cut after ``a_t``.
        episode_starts: ``(E,)`` int64 flat index of each episode's first transition.
        episode_lengths: ``(E,)`` int64 transitions per episode.
        observation_space: The env's (raw) observation space.
        action_space: The env's Box action space.
        encoder: Encodes raw observations as the features stored here.
        make_env: Builds the env to evaluate in (``None`` when the dataset names none).
        ref_min_score: Return of the reference "random" policy (Minari metadata), if given.
        ref_max_score: Return of the reference "expert" policy, if given.
    """

    dataset_id: str
    observations: np.ndarray
    next_observations: np.ndarray
    actions: np.ndarray
    next_actions: np.ndarray
    next_valid: np.ndarray
    rewards: np.ndarray
    terminations: np.ndarray
    truncations: np.ndarray
    episode_starts: np.ndarray
    episode_lengths: np.ndarray
    observation_space: gym.Space
    action_space: gym.spaces.Box
    encoder: FeatureEncoder
    make_env: Callable[[], gym.Env] | None = None
    ref_min_score: float | None = None
    ref_max_score: float | None = None

    @property
    def num_transitions(self) -> int:
        """``N``."""
        return int(self.rewards.shape[0])

    @property
    def num_episodes(self) -> int:
        """``E``."""
        return int(self.episode_starts.shape[0])

    @property
    def nbytes(self) -> int:
        """Bytes held by the transition arrays."""
        names = ("observations", "next_observations", "actions", "next_actions", "rewards")
        return int(sum(getattr(self, n).nbytes for n in names))

    def episode_returns(self, rewards: np.ndarray | None = None) -> np.ndarray:
        """``(E,)`` sum of ``rewards (N,)`` (default: the dataset's) over each episode."""
        r = self.rewards if rewards is None else rewards
        return np.add.reduceat(np.asarray(r, np.float64), self.episode_starts)

    def normalized_score(self, returns: np.ndarray | float) -> np.ndarray | None:
        """``100 (R - ref_min) / (ref_max - ref_min)`` (D4RL's), or None without references."""
        if self.ref_min_score is None or self.ref_max_score is None:
            return None
        span = self.ref_max_score - self.ref_min_score
        return 100.0 * (np.asarray(returns, np.float64) - self.ref_min_score) / span


def _check_spaces(observation_space: gym.Space, action_space: gym.Space, who: str) -> None:
    if not isinstance(action_space, gym.spaces.Box):
        raise SpaceError(
            f"{who}: the offline agents (STAR, IQL, TD3+BC) need a continuous Box action "
            f"space; got {action_space!r}. Use a dataset of a continuous-control env."
        )
    try:
        FeatureEncoder(observation_space, action_space)
    except SpaceError as exc:
        raise SpaceError(f"{who}: {exc}") from None


def _episode_layout(terminations: np.ndarray, truncations: np.ndarray) -> np.ndarray:
    """Episode lengths of back-to-back episodes ending where terminated or truncated."""
    ends = np.flatnonzero(terminations | truncations)
    n = terminations.shape[0]
    if ends.size == 0 or ends[-1] != n - 1:
        ends = np.append(ends, n - 1)
    return np.diff(np.concatenate(([-1], ends))).astype(np.int64)


def _next_actions(actions: np.ndarray, lengths: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    nxt = np.zeros_like(actions)
    nxt[:-1] = actions[1:]
    valid = np.ones(actions.shape[0], np.float32)
    last = np.cumsum(lengths) - 1
    valid[last] = 0.0
    nxt[last] = 0.0
    return nxt, valid


def _build(
    dataset_id: str,
    obs: np.ndarray,
    next_obs: np.ndarray,
    actions: np.ndarray,
    rewards: np.ndarray,
    terminations: np.ndarray,
    truncations: np.ndarray,
    lengths: np.ndarray,
    observation_space: gym.Space,
    action_space: gym.spaces.Box,
    make_env: Callable[[], gym.Env] | None,
    ref_min: float | None,
    ref_max: float | None,
) -> OfflineDataset:
    encoder = FeatureEncoder(observation_space, action_space)
    acts = np.asarray(actions, np.float32).reshape(len(rewards), -1)
    nxt, valid = _next_actions(acts, lengths)
    starts = np.concatenate(([0], np.cumsum(lengths)[:-1])).astype(np.int64)
    return OfflineDataset(
        dataset_id=dataset_id,
        observations=obs,
        next_observations=next_obs,
        actions=acts,
        next_actions=nxt,
        next_valid=valid,
        rewards=np.asarray(rewards, np.float32),
        terminations=np.asarray(terminations, np.float32),
        truncations=np.asarray(truncations, np.float32),
        episode_starts=starts,
        episode_lengths=lengths,
        observation_space=observation_space,
        action_space=action_space,
        encoder=encoder,
        make_env=make_env,
        ref_min_score=ref_min,
        ref_max_score=ref_max,
    )


def from_arrays(
    observations: np.ndarray,
    actions: np.ndarray,
    rewards: np.ndarray,
    terminations: np.ndarray,
    truncations: np.ndarray,
    next_observations: np.ndarray | None = None,
    env: str | Callable[[], gym.Env] | None = None,
    observation_space: gym.Space | None = None,
    action_space: gym.spaces.Box | None = None,
    dataset_id: str = "arrays",
    ref_min_score: float | None = None,
    ref_max_score: float | None = None,
) -> OfflineDataset:
    """An offline dataset from a user's own arrays (D4RL's flat layout).

    Episodes are the runs of transitions up to each ``terminations | truncations`` flag (the
    arrays' end closes the last one).

    Args:
        observations: ``(N, *obs_shape)`` ``s_t`` (Box observations).
        actions: ``(N, *act_shape)`` ``a_t`` in the env's scale.
        rewards: ``(N,)``.
        terminations: ``(N,)`` bool, ``s_{t+1}`` is terminal.
        truncations: ``(N,)`` bool, the episode was cut after ``a_t``.
        next_observations: ``(N, *obs_shape)`` ``s_{t+1}``; default ``observations[t + 1]`` inside
            an episode and ``observations[t]`` at its last step (only bootstrapped if truncated).
        env: Gymnasium id or factory of the env to evaluate in (gives the spaces when they are
            not passed).
        observation_space: Default: the env's, else an unbounded Box of the arrays' shape.
        action_space: Default: the env's, else a ``[-1, 1]`` Box of the arrays' shape.
        dataset_id: Name recorded with labels and results.
        ref_min_score: Reference return of a random policy (for normalised scores).
        ref_max_score: Reference return of an expert policy.

    Raises:
        ConfigError: Arrays of different lengths, or no transition.
        SpaceError: A non-Box action space or an observation space pbrl-gym cannot encode.
    """
    n = int(np.shape(rewards)[0])
    arrays = {"observations": observations, "actions": actions, "terminations": terminations}
    arrays |= {"truncations": truncations}
    if next_observations is not None:
        arrays["next_observations"] = next_observations
    bad = {k: np.shape(v)[0] for k, v in arrays.items() if np.shape(v)[0] != n}
    if n == 0 or bad:
        raise ConfigError(
            f"from_arrays: expected every array to hold the same number N >= 1 of transitions "
            f"as rewards (N={n}); got {bad or 'N=0'}. Pass one row per transition."
        )
    make_env = (lambda: gym.make(env)) if isinstance(env, str) else env
    if (observation_space is None or action_space is None) and make_env is not None:
        probe = make_env()
        observation_space = observation_space or probe.observation_space
        action_space = action_space or probe.action_space
        probe.close()
    obs = np.asarray(observations, np.float32)
    act = np.asarray(actions, np.float32)
    if observation_space is None:
        observation_space = gym.spaces.Box(-np.inf, np.inf, obs.shape[1:], np.float32)
    if action_space is None:
        action_space = gym.spaces.Box(-1.0, 1.0, act.shape[1:], np.float32)
    _check_spaces(observation_space, action_space, "from_arrays")
    term = np.asarray(terminations, bool)
    trunc = np.asarray(truncations, bool)
    lengths = _episode_layout(term, trunc)
    enc = FeatureEncoder(observation_space, action_space)
    feats = enc.encode_obs(obs)
    if next_observations is None:
        nxt = np.empty_like(feats)
        nxt[:-1] = feats[1:]
        last = np.cumsum(lengths) - 1
        nxt[last] = feats[last]
    else:
        nxt = enc.encode_obs(np.asarray(next_observations, np.float32))
    return _build(
        dataset_id, feats, nxt, act, np.asarray(rewards), term, trunc, lengths,
        observation_space, action_space, make_env, ref_min_score, ref_max_score,
    )  # fmt: skip


def _stack_obs(parts: list[Any]) -> Any:
    if isinstance(parts[0], dict):
        return {k: _stack_obs([p[k] for p in parts]) for k in parts[0]}
    return np.concatenate(parts)


def load_minari(dataset: str | os.PathLike[str] | Any) -> OfflineDataset:
    """Load a local Minari dataset into an :class:`OfflineDataset`.

    Args:
        dataset: A Minari id found under ``MINARI_DATASETS_PATH`` (e.g.
            ``"mujoco/hopper/medium-v0"``, fetched beforehand with ``minari download``), the path
            of a dataset folder (the one holding ``data/``), or a ``minari.MinariDataset``.

    Raises:
        FileNotFoundError: No such local dataset (nothing is downloaded).
        SpaceError: A non-Box action space or an observation space pbrl-gym cannot encode.
    """
    import minari

    if isinstance(dataset, minari.MinariDataset):
        mds = dataset
    else:
        path = Path(dataset)
        if (path / "data").is_dir():
            mds = minari.MinariDataset(path / "data")
        elif path.name == "data" and path.is_dir():
            mds = minari.MinariDataset(path)
        else:
            try:
                mds = minari.load_dataset(str(dataset))
            except FileNotFoundError:
                local = sorted(minari.list_local_datasets())
                raise FileNotFoundError(
                    f"load_minari({str(dataset)!r}): no local Minari dataset of that id or path; "
                    f"the local ones (under {minari.storage.get_dataset_path()}) are "
                    f"{local or 'none'}. Fetch it first with `minari download {dataset}` where "
                    "the network is reachable, write one with `pbrl-gym collect`, or set "
                    "MINARI_DATASETS_PATH to the folder that holds it."
                ) from None
    _check_spaces(mds.observation_space, mds.action_space, f"load_minari({mds.id!r})")
    encoder = FeatureEncoder(mds.observation_space, mds.action_space)
    obs, nxt, act, rew, term, trunc, lengths = [], [], [], [], [], [], []
    for ep in mds.iterate_episodes():
        o = encoder.encode_obs(ep.observations)  # (T + 1, obs_dim)
        obs.append(o[:-1])
        nxt.append(o[1:])
        act.append(np.asarray(ep.actions, np.float32).reshape(len(ep.rewards), -1))
        rew.append(np.asarray(ep.rewards, np.float32))
        term.append(np.asarray(ep.terminations, bool))
        trunc.append(np.asarray(ep.truncations, bool))
        lengths.append(len(ep.rewards))
    meta = mds.storage.metadata
    ref_min, ref_max = meta.get("ref_min_score"), meta.get("ref_max_score")
    return _build(
        str(mds.id), np.concatenate(obs), np.concatenate(nxt), np.concatenate(act),
        np.concatenate(rew), np.concatenate(term), np.concatenate(trunc),
        np.asarray(lengths, np.int64), mds.observation_space, mds.action_space,
        (lambda: mds.recover_environment(eval_env=True)) if mds.env_spec is not None else None,
        None if ref_min is None else float(ref_min), None if ref_max is None else float(ref_max),
    )  # fmt: skip


def load_dataset(dataset: str | os.PathLike[str] | OfflineDataset | Any) -> OfflineDataset:
    """An :class:`OfflineDataset` as is, or :func:`load_minari` of an id, path or Minari dataset."""
    if isinstance(dataset, OfflineDataset):
        return dataset
    return load_minari(dataset)
