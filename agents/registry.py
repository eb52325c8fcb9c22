"""Registry of agent classes by algorithm name, and :func:`load` for checkpoints.

Every agent class registers itself under one or more algorithm names with :func:`register`.
A checkpoint written by ``agent.save(path)`` is a ``torch.save`` dictionary whose ``"algo"`` key
names the registered class; :func:`load` reads it and hands it to that class's
``from_checkpoint(checkpoint, env=None, device=None)`` classmethod.

Agent classes expected by the registry implement:

* ``from_checkpoint(checkpoint: dict, env=None, device=None) -> agent`` (classmethod),
* ``save(path)`` writing ``{"algo": <registered name>, ...}`` with ``torch.save``,
* ``learn(total_steps)`` and ``predict(obs, deterministic=True) -> action``.

Optionally a class declares ``action_space_kinds: tuple[str, ...]`` (``"box"`` and/or
``"discrete"``), which :func:`algos_for` uses to list the algorithms that fit an action space.

Example:
    >>> from agents import registry
    >>> @registry.register("my-algo")
    ... class MyAgent:
    ...     action_space_kinds = ("box",)
    >>> registry.get("my-algo") is MyAgent
    True
    >>> registry.unregister("my-algo")
"""

from __future__ import annotations

import importlib
import os
from collections.abc import Callable
from typing import Any, TypeVar

from pbrl_gym.errors import ConfigError, PbRLError

__all__ = [
    "register",
    "unregister",
    "get",
    "names",
    "algos_for",
    "load",
    "restore",
    "CheckpointError",
]

T = TypeVar("T", bound=type)

_REGISTRY: dict[str, type] = {}

# Modules that register built-in agents on import; imported lazily so that `import agents.registry`
# stays cheap and a missing optional module does not break the others.
_BUILTIN_MODULES: tuple[str, ...] = (
    "agents.td3",
    "agents.sac",
    "agents.star",
    "agents.pebble",
    "agents.surf",
    "agents.mrn",
    "agents.qpa",
    "agents.graph_q",
    "agents.discrete_agents",
)
_builtins_loaded = False


class CheckpointError(PbRLError, ValueError):
    """A file that is not a pbrl-gym agent checkpoint, or names an unknown algorithm."""


def register(name: str, *aliases: str) -> Callable[[T], T]:
    """Class decorator registering an agent class under ``name`` (and optional aliases).

    The class gets an ``algo`` attribute set to ``name`` unless it already defines one.

    Args:
        name: Algorithm name, e.g. ``"star"``; lower case, as typed on the command line.
        *aliases: Further names resolving to the same class.

    Returns:
        The decorator, which returns the class unchanged (apart from ``algo``).

    Raises:
        ConfigError: If a name is already taken by a different class.
    """

    def decorator(cls: T) -> T:
        for key in (name, *aliases):
            other = _REGISTRY.get(key)
            if other is not None and other.__qualname__ != cls.__qualname__:
                raise ConfigError(
                    f"register({key!r}): the name is already taken by {other.__module__}."
                    f"{other.__qualname__}; got {cls.__module__}.{cls.__qualname__}. "
                    "Pick another algorithm name."
                )
            _REGISTRY[key] = cls
        if "algo" not in cls.__dict__:
            cls.algo = name  # type: ignore[attr-defined]
        return cls

    return decorator


def unregister(name: str) -> None:
    """Remove ``name`` from the registry (no error if it is absent)."""
    _REGISTRY.pop(name, None)


def _load_builtins() -> None:
    global _builtins_loaded
    if _builtins_loaded:
        return
    _builtins_loaded = True
    for module in _BUILTIN_MODULES:
        try:
            importlib.import_module(module)
        except ModuleNotFoundError as exc:  # the module itself is absent: skip it
            if exc.name != module:
                raise


def names() -> list[str]:
    """Sorted list of every registered algorithm name (built-in agents included)."""
    _load_builtins()
    return sorted(_REGISTRY)


def get(name: str) -> type:
    """Return the agent class registered under ``name``.

    Raises:
        ConfigError: If no class is registered under that name.
    """
    if name not in _REGISTRY:
        _load_builtins()
    try:
        return _REGISTRY[name]
    except KeyError:
        raise ConfigError(
            f"Unknown algorithm {name!r}; expected one of {sorted(_REGISTRY)}."
        ) from None


def algos_for(kind: str) -> list[str]:
    """Registered algorithm names whose class declares ``kind`` in ``action_space_kinds``.

    Args:
        kind: ``"box"`` or ``"discrete"``.
    """
    _load_builtins()
    return sorted(
        key for key, cls in _REGISTRY.items() if kind in getattr(cls, "action_space_kinds", ())
    )


def load(path: str | os.PathLike[str], env: Any = None, device: str | None = None) -> Any:
    """Load an agent saved with ``agent.save(path)``, whatever its algorithm.

    Only open checkpoints you trust: they are unpickled with ``torch.load(weights_only=False)``.

    Args:
        path: The checkpoint file.
        env: Optional environment to attach instead of the one recorded in the checkpoint.
        device: Optional torch device for the networks (default: the agent's saved device
            if available, else CPU).

    Returns:
        The restored agent, ready to ``predict`` or to continue ``learn``.

    Raises:
        CheckpointError: If the file is not an agent checkpoint or names an unknown algorithm.
        FileNotFoundError: If ``path`` does not exist.
    """
    import torch

    checkpoint = torch.load(os.fspath(path), map_location="cpu", weights_only=False)
    return restore(checkpoint, path, env=env, device=device)


def restore(checkpoint: Any, path: str | os.PathLike[str], env: Any = None,
            device: str | None = None) -> Any:  # fmt: skip
    """:func:`load` of a checkpoint already read from ``path`` (``torch.load``'s result)."""
    if not isinstance(checkpoint, dict) or "algo" not in checkpoint:
        raise CheckpointError(
            f"load({os.fspath(path)!r}): expected a dict with an 'algo' key written by "
            f"agent.save(); got {type(checkpoint).__name__}"
            + (f" with keys {sorted(checkpoint)[:8]}" if isinstance(checkpoint, dict) else "")
        )
    if str(checkpoint["algo"]).startswith("offline-"):
        raise CheckpointError(
            f"load({os.fspath(path)!r}): the checkpoint of an offline agent "
            f"({checkpoint['algo']}, written by pbrl-gym train-offline); expected one of "
            "pbrl-gym train. Load it with agents.offline.OfflineAgent.load_policy(path)."
        )
    try:
        cls = get(checkpoint["algo"])
    except ConfigError as exc:
        raise CheckpointError(f"load({os.fspath(path)!r}): {exc}") from None
    return cls.from_checkpoint(checkpoint, env=env, device=device)
