from __future__ import annotations

from pathlib import Path

import pytest

from benchmarks.pendulum_datasets import make_dataset


@pytest.fixture(scope="session")
def minari_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A private MINARI_DATASETS_PATH for the session."""
    import os

    root = tmp_path_factory.mktemp("minari")
    old = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = str(root)
    yield root
    if old is None:
        os.environ.pop("MINARI_DATASETS_PATH", None)
    else:
        os.environ["MINARI_DATASETS_PATH"] = old


@pytest.fixture(scope="session")
def pendulum_id(minari_root: Path) -> str:
    """A 6-episode Pendulum-v1 Minari dataset (two policies), written once per session."""
    make_dataset("test/pendulum/small-v0", 3, 0.3, seed=0)
    return "test/pendulum/small-v0"
