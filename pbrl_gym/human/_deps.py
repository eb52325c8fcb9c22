"""The ``web`` extra's modules, imported where they are needed with an error that says how to
install them."""

from __future__ import annotations

import importlib
from types import ModuleType


def web_module(name: str, needed_by: str) -> ModuleType:
    """Import ``name`` (``fastapi``, ``uvicorn``, ``av``) for ``needed_by``.

    Raises:
        ImportError: It is not installed; the message names the extra that installs it.
    """
    try:
        return importlib.import_module(name)
    except ImportError as exc:
        raise ImportError(
            f"{needed_by} needs {name}, which could not be imported ({exc}). Install the web "
            "extra in the pbrl-gym checkout: pip install -e '.[web]'"
        ) from exc
