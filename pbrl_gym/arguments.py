"""Checks of the arguments that :class:`~pbrl_gym.PreferenceEnv` and
:class:`~pbrl_gym.PreferenceVectorEnv` share, each naming the wrapper, what it expected and what
it got.

Example:
    >>> from pbrl_gym import PreferenceConfig, ScriptedTeacher
    >>> check_arguments("PreferenceEnv", PreferenceConfig(), ScriptedTeacher(), None, 0)
    >>> try:
    ...     check_arguments("PreferenceEnv", PreferenceConfig(), ScriptedTeacher, None, 0)
    ... except ConfigError as err:
    ...     print(str(err)[:47])
    PreferenceEnv teacher expected an instance; got
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from pbrl_gym.config import PreferenceConfig
from pbrl_gym.errors import ConfigError
from pbrl_gym.teachers import Teacher

__all__ = ["check_arguments", "check_segment_fits", "is_count"]


def check_arguments(who: str, config: Any, teacher: Any, store: Any, seed: Any) -> None:
    """Raise :class:`~pbrl_gym.errors.ConfigError` for a bad ``config``, ``teacher``,
    ``store`` or ``seed`` of the wrapper ``who``."""
    if not isinstance(config, PreferenceConfig):
        raise ConfigError(
            f"{who} config must be a pbrl_gym.PreferenceConfig; got {type(config).__name__}"
        )
    if config.feedback_every is not None and teacher is None:
        raise ConfigError(
            f"{who} got feedback_every={config.feedback_every} but no teacher: automatic "
            "feedback needs a teacher, e.g. teacher=pbrl_gym.ScriptedTeacher()"
        )
    if isinstance(teacher, type):
        raise ConfigError(
            f"{who} teacher expected an instance; got the class {teacher.__name__} (write "
            f"teacher={teacher.__name__}())"
        )
    if seed is not None and (
        isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0
    ):
        raise ConfigError(f"{who} seed expected None or an int >= 0; got {seed!r}")
    if store is not None and not isinstance(store, (str, os.PathLike)):
        raise ConfigError(f"{who} store expected a file path (str or Path) or None; got {store!r}")
    if teacher is not None and not isinstance(teacher, Teacher):
        raise ConfigError(
            f"{who} teacher must have a label(batch) method; got {type(teacher).__name__}"
        )


def check_segment_fits(who: str, segment_length: int, env: Any) -> None:
    """Raise :class:`~pbrl_gym.errors.ConfigError` when ``segment_length`` exceeds the time
    limit of ``env`` (a Gymnasium env, or a vector env: its spec, else its sub-envs' specs), so
    that no segment could ever be complete. Envs without a known limit pass."""
    specs = [getattr(env, "spec", None)]
    if specs[0] is None:  # a vector env built by hand: look at its sub-envs where it has them
        specs = [getattr(e, "spec", None) for e in getattr(env, "envs", ())]
    limits = [s.max_episode_steps for s in specs if getattr(s, "max_episode_steps", None)]
    if limits and segment_length > min(limits):
        limit, name = min(limits), next(s.id for s in specs if s is not None)
        raise ConfigError(
            f"{who}: segment_length={segment_length} is longer than the env's time limit of "
            f"{limit} steps ({name}), so no segment would ever be complete; use "
            f"segment_length <= {limit}"
        )


def is_count(x: Any) -> bool:
    """Whether ``x`` is an int (NumPy's too, not a bool) of at least 1."""
    return isinstance(x, int | np.integer) and not isinstance(x, bool) and x >= 1
