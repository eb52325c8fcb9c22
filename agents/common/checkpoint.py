"""Agent checkpoints: one format version, atomic writes, one rebuild path for every agent.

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

__all__ = ["FORMAT", "check_format", "config_from_dict", "rebuild", "save_atomic"]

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
    """
    check_format(checkpoint, cls.__name__)
    if env is None:
        from agents.common.envs import env_from_checkpoint

        env = env_from_checkpoint(checkpoint, cls.__name__)
    agent = cls(
        env,
        config_from(checkpoint["config"]),
        seed=int(checkpoint["seed"]),
        device=device or "cpu",
        env_spec=checkpoint.get("env_spec"),
    )
    agent.load_state_dict(checkpoint)
    return agent
