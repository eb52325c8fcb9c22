"""Write a Minari dataset of a trained agent's episodes (``pbrl-gym collect``).

Each action is the agent's deterministic action plus Gaussian noise of std ``noise`` (in units
of half the action range), clipped to the action space; ``noise=1`` is close to a uniformly
random policy on most tasks. Whole episodes go to ``minari.create_dataset_from_buffers`` (which,
unlike ``minari.DataCollector``, needs no jax). Mixtures of several checkpoints or noise levels
(medium-replay-like data) are :func:`combine` of such datasets.

Example:
    >>> import gymnasium as gym, numpy as np, tempfile, os
    >>> _ = os.environ.setdefault("MINARI_DATASETS_PATH", tempfile.mkdtemp())
    >>> env = gym.make("Pendulum-v1")
    >>> ds = collect_policy(lambda obs: np.zeros(1, np.float32), env, "doc/pendulum/zero-v0",
    ...                     episodes=2, noise=0.5, seed=0)
    >>> ds.total_episodes, ds.total_steps
    (2, 400)
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np

from pbrl_gym.errors import ConfigError, SpaceError

__all__ = ["check_new_dataset_id", "episode_buffer", "collect_policy", "collect", "combine"]


def check_new_dataset_id(dataset_id: str) -> None:
    """Raise :class:`ConfigError` unless ``dataset_id`` is a well-formed Minari id that no
    local dataset has yet (checked before any episode is recorded).
    """
    from minari.dataset.minari_dataset import parse_dataset_id
    from minari.storage import get_dataset_path

    form = "(namespace/)name-vN, e.g. pbrl/pendulum/medium-v0"
    try:
        _, _, version = parse_dataset_id(dataset_id)
    except (ValueError, TypeError):
        version = None
    if version is None:
        raise ConfigError(f"collect: dataset id {dataset_id!r} is not of the form {form}.")
    path = get_dataset_path(dataset_id)
    if os.path.exists(path):
        raise ConfigError(
            f"collect: a local Minari dataset {dataset_id!r} already exists ({path}); expected a "
            "new id. Raise its version (-vN) or delete the folder."
        )


def episode_buffer(
    policy: Callable[[Any], np.ndarray],
    env: gym.Env,
    noise: float,
    rng: np.random.Generator,
    seed: int,
    episode_id: int,
    max_steps: int = 100_000,
) -> Any:
    """Run one episode of ``policy`` with action noise into a ``minari`` ``EpisodeBuffer``."""
    from minari.data_collector import EpisodeBuffer

    space = env.action_space
    half = (space.high - space.low) / 2.0
    obs, _ = env.reset(seed=seed)
    observations, actions, rewards, terms, truncs = [obs], [], [], [], []
    while True:
        a = np.asarray(policy(obs), np.float64) + noise * half * rng.standard_normal(space.shape)
        a = np.clip(a, space.low, space.high).astype(space.dtype)
        obs, r, terminated, truncated, _ = env.step(a)
        observations.append(obs)
        actions.append(a)
        rewards.append(float(r))
        terms.append(bool(terminated))
        truncs.append(bool(truncated) or (len(rewards) >= max_steps and not terminated))
        if terms[-1] or truncs[-1]:
            break
    return EpisodeBuffer(
        id=episode_id, seed=seed, observations=_stack(observations),
        actions=np.stack(actions), rewards=np.asarray(rewards), terminations=np.asarray(terms),
        truncations=np.asarray(truncs),
    )  # fmt: skip


def _stack(observations: list[Any]) -> Any:
    """Stack an episode's observations, key by key for Dict observations (Minari's layout)."""
    if isinstance(observations[0], dict):
        return {k: _stack([o[k] for o in observations]) for k in observations[0]}
    return np.stack(observations)


def collect_policy(
    policy: Callable[[Any], np.ndarray],
    env: gym.Env,
    dataset_id: str,
    episodes: int,
    noise: float = 0.0,
    seed: int = 0,
    ref_min_score: float | None = None,
    ref_max_score: float | None = None,
    algorithm_name: str | None = None,
    description: str | None = None,
) -> Any:
    """Run ``episodes`` noisy episodes of ``policy`` in ``env`` and write them as a Minari dataset.

    Args:
        policy: Maps one observation to an env action.
        env: A Gymnasium env with a spec (the dataset records it for ``recover_environment``).
        dataset_id: Minari id ``namespace/name-vN`` written under ``MINARI_DATASETS_PATH``.
        episodes: Episodes to run; episode ``i`` is reset with ``seed + i``.
        noise: Std of the Gaussian action noise in units of half the action range.
        seed: Reset and noise seed.
        ref_min_score: Reference random return recorded for normalised scores.
        ref_max_score: Reference expert return.
        algorithm_name: Recorded in the dataset's metadata.
        description: Recorded in the dataset's metadata.

    Returns:
        The new ``minari.MinariDataset``.

    Raises:
        ConfigError: A malformed or already used ``dataset_id``, or ``episodes < 1`` or
            ``noise < 0``.
    """
    import minari

    check_new_dataset_id(dataset_id)

    if not isinstance(env.action_space, gym.spaces.Box):
        raise SpaceError(f"collect: expected a Box action space; got {env.action_space!r}.")
    if episodes < 1 or noise < 0:
        raise ConfigError(
            f"collect: expected episodes >= 1 and noise >= 0; got {episodes} and {noise}."
        )
    rng = np.random.default_rng(seed)
    buffers = [episode_buffer(policy, env, noise, rng, seed + i, i) for i in range(episodes)]
    return minari.create_dataset_from_buffers(
        dataset_id, buffers, env=env.spec, eval_env=env.spec,
        algorithm_name=algorithm_name or "pbrl-gym collect",
        author="pbrl-gym", author_email="none", code_permalink="none",
        description=description or f"{episodes} episodes, action noise {noise}",
        ref_min_score=ref_min_score, ref_max_score=ref_max_score,
    )  # fmt: skip


def collect(
    checkpoint: str | os.PathLike[str],
    dataset_id: str,
    episodes: int,
    noise: float = 0.0,
    seed: int = 0,
    ref_min_score: float | None = None,
    ref_max_score: float | None = None,
) -> Any:
    """:func:`collect_policy` of an agent saved by ``agent.save`` (loaded with ``agents.load``)
    in its own (true-reward) env."""
    import agents
    from agents.common.envs import make_base_env

    check_new_dataset_id(dataset_id)
    agent = agents.load(checkpoint)
    spec = getattr(agent, "env_spec", None)
    if not spec:
        raise ConfigError(
            f"collect({os.fspath(checkpoint)!r}): the checkpoint records no env_spec; expected "
            "a run of pbrl-gym train."
        )
    env = make_base_env(spec["env_id"], spec.get("env_kwargs"))
    if env.spec is None:
        raise ConfigError(f"collect: env {spec['env_id']!r} has no Gymnasium spec to record.")
    name = f"{agent.algo} checkpoint {os.fspath(checkpoint)}"
    return collect_policy(
        lambda o: agent.predict(o, deterministic=True), env, dataset_id, episodes, noise, seed,
        ref_min_score, ref_max_score, algorithm_name=name,
    )  # fmt: skip


def combine(dataset_ids: Sequence[str], new_dataset_id: str) -> Any:
    """``minari.combine_datasets`` of local datasets (e.g. several noise levels)."""
    import minari

    return minari.combine_datasets([minari.load_dataset(d) for d in dataset_ids], new_dataset_id)
