"""Agent checkpoints: one format version, atomic writes, one rebuild path for every agent.

A checkpoint that records its env's spaces (:func:`env_spaces`, under ``"env_spaces"``) is
only restored into an env with the same observation and action spaces
(:func:`check_env_spaces`); the error names both envs and their spaces instead of a torch size
mismatch.

Example:
    >>> check_format({"format": FORMAT, "algo": "star"}, "STAR")
    >>> check_format({"format": 1, "algo": "star"}, "STAR")
    Traceback (most recent call last):
    ...
    agents.registry.CheckpointError: STAR checkpoint has format version 1; ...
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import fields, is_dataclass
from typing import Any, get_type_hints

from pbrl_gym._files import save_atomic
from pbrl_gym.errors import ConfigError

__all__ = [
    "FORMAT",
    "check_env_spaces",
    "check_format",
    "config_from_dict",
    "env_spaces",
    "rebuild",
    "save_atomic",
]

FORMAT = 2
"""Version of the checkpoint layout written by ``agent.save``."""


def check_format(checkpoint: dict[str, Any], who: str) -> None:
    """Raise :class:`~agents.registry.CheckpointError` unless ``checkpoint`` has :data:`FORMAT`."""
    from agents.registry import CheckpointError

    found = checkpoint.get("format")
    if found != FORMAT:
        raise CheckpointError(
            f"{who} checkpoint has format version {found}; this pbrl-gym reads version "
            f"{FORMAT}. Load it with the pbrl-gym version that wrote it, or train again."
        )


def _space(space: Any) -> dict[str, Any]:
    """What of a space an agent's networks and memory depend on, as plain data."""
    name = type(space).__name__
    if name == "Discrete":
        return {"type": name, "n": int(space.n), "start": int(space.start)}
    shape = getattr(space, "shape", None)
    dtype = getattr(space, "dtype", None)
    return {
        "type": name,
        "shape": None if shape is None else [int(n) for n in shape],
        "dtype": None if dtype is None else str(dtype),
    }


def _env_name(env: Any) -> str:
    spec = getattr(env, "spec", None)
    if getattr(spec, "id", None):
        return str(spec.id)
    return type(getattr(env, "unwrapped", env)).__name__


def env_spaces(env: Any) -> dict[str, Any]:
    """``{"env": id or class name, "observation_space": ..., "action_space": ...}`` of ``env``,
    the spaces as plain dicts (type, and ``n``/``start`` or ``shape``/``dtype``).

    Example:
        >>> import gymnasium as gym
        >>> env_spaces(gym.make("FrozenLake-v1"))["observation_space"]
        {'type': 'Discrete', 'n': 16, 'start': 0}
    """
    return {
        "env": _env_name(env),
        "observation_space": _space(env.observation_space),
        "action_space": _space(env.action_space),
    }


def _describe(space: dict[str, Any]) -> str:
    if space["type"] == "Discrete":
        start = f", start={space['start']}" if space["start"] else ""
        return f"Discrete({space['n']}{start})"
    shape = tuple(space["shape"]) if space.get("shape") is not None else None
    return f"{space['type']}(shape={shape}, dtype={space.get('dtype')})"


def check_env_spaces(checkpoint: dict[str, Any], env: Any, who: str) -> None:
    """Raise :class:`~agents.registry.CheckpointError` unless ``env`` has the observation and
    action spaces the checkpoint's ``"env_spaces"`` records (nothing to check without it)."""
    from agents.registry import CheckpointError

    saved = checkpoint.get("env_spaces")
    if saved is None:
        return
    here = env_spaces(env)
    keys = ("observation_space", "action_space")
    if all(saved[k] == here[k] for k in keys):
        return
    spec = checkpoint.get("env_spec") or {}
    trained = spec.get("env_id") or saved.get("env")

    def spaces(d: dict[str, Any]) -> str:
        obs, act = _describe(d["observation_space"]), _describe(d["action_space"])
        return f"observations {obs}, actions {act}"

    raise CheckpointError(
        f"{who}: the checkpoint was trained on {trained} ({spaces(saved)}); the env given, "
        f"{here['env']}, has {spaces(here)}. Use an env built like the training one "
        "(agents.load(path) with no env rebuilds it from the checkpoint's env_spec)."
    )


def config_from_dict(cls: type, d: dict[str, Any]) -> Any:
    """Rebuild the (nested) frozen dataclass ``cls`` from ``dataclasses.asdict`` output.

    Lists become tuples; nested dicts become the field's dataclass type.

    Raises:
        ConfigError: For a key that is not a field.
    """
    hints = get_type_hints(cls)
    names = {f.name for f in fields(cls)}
    kwargs = {}
    for k, v in d.items():
        if k not in names:
            raise ConfigError(
                f"{cls.__name__}: unknown field {k!r}; expected one of {sorted(names)}"
            )
        if isinstance(v, dict):
            sub = next((t for t in _types(hints[k]) if is_dataclass(t)), None)
            if sub is not None:
                v = config_from_dict(sub, v)
        elif isinstance(v, list):
            v = tuple(v)
        kwargs[k] = v
    return cls(**kwargs)


def _types(hint: Any) -> tuple[Any, ...]:
    args = getattr(hint, "__args__", None)
    return tuple(args) if args else (hint,)


def rebuild(
    cls: type,
    checkpoint: dict[str, Any],
    config_from: Callable[[dict[str, Any]], Any],
    env: Any = None,
    device: str | None = None,
) -> Any:
    """An agent of ``cls`` restored from its ``state_dict()`` output (``agents.load`` uses it).

    Args:
        cls: The agent class.
        checkpoint: What ``agent.state_dict()`` returned.
        config_from: Rebuilds the agent's config from its saved dict.
        env: Env to attach; None rebuilds the one the checkpoint's ``env_spec`` records.
        device: Torch device (default CPU).

    Raises:
        CheckpointError: For another format version, or an env whose spaces differ from the
            ones the checkpoint records.
    """
    check_format(checkpoint, cls.__name__)
    if env is None:
        from agents.common.envs import env_from_checkpoint

        env = env_from_checkpoint(checkpoint, cls.__name__)
    check_env_spaces(checkpoint, env, f"{cls.__name__}.from_checkpoint")
    agent = cls(
        env,
        config_from(checkpoint["config"]),
        seed=int(checkpoint["seed"]),
        device=device or "cpu",
        env_spec=checkpoint.get("env_spec"),
    )
    agent.load_state_dict(checkpoint)
    return agent
