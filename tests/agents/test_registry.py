from __future__ import annotations

import pytest
import torch

from agents import registry
from pbrl_gym.errors import ConfigError


def test_register_and_get_roundtrip():
    @registry.register("test-algo-a", "test-algo-a-alias")
    class A:
        action_space_kinds = ("discrete",)

    try:
        assert registry.get("test-algo-a") is A
        assert registry.get("test-algo-a-alias") is A
        assert A.algo == "test-algo-a"
        assert "test-algo-a" in registry.algos_for("discrete")
        assert "test-algo-a" not in registry.algos_for("box")
    finally:
        registry.unregister("test-algo-a")
        registry.unregister("test-algo-a-alias")


def test_name_clash_raises():
    @registry.register("test-algo-b")
    class B:
        pass

    try:
        with pytest.raises(ConfigError, match="already taken"):

            @registry.register("test-algo-b")
            class C:
                pass
    finally:
        registry.unregister("test-algo-b")


def test_unknown_name_raises():
    with pytest.raises(ConfigError, match="Unknown algorithm 'no-such-algo'"):
        registry.get("no-such-algo")


def test_load_dispatches_on_algo_key(tmp_path):
    @registry.register("test-algo-d")
    class D:
        @classmethod
        def from_checkpoint(cls, checkpoint, env=None, device=None):
            obj = cls()
            obj.value = checkpoint["value"]
            return obj

    try:
        path = tmp_path / "ckpt.pt"
        torch.save({"algo": "test-algo-d", "value": 7}, path)
        agent = registry.load(path)
        assert isinstance(agent, D) and agent.value == 7
    finally:
        registry.unregister("test-algo-d")


def test_load_rejects_foreign_files(tmp_path):
    path = tmp_path / "bad.pt"
    torch.save({"weights": 1}, path)
    with pytest.raises(registry.CheckpointError, match="'algo' key"):
        registry.load(path)
    torch.save({"algo": "nope-never-registered"}, path)
    with pytest.raises(registry.CheckpointError, match="Unknown algorithm"):
        registry.load(path)
