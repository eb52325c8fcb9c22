from __future__ import annotations

import os
import sys

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces

from pbrl_gym.errors import PbRLError, SpaceError, SuiteNotInstalledError, UnknownEnvError
from pbrl_gym.suites import KNOWN_PREFIXES, make
from pbrl_gym.suites._common import (
    FlattenDictObservation,
    Float32Observation,
    SuccessInfo,
    configure_headless_gl,
    float32_box,
)


class DictObs(gym.ObservationWrapper):
    """Pendulum with its observation split into a Dict of two Box entries."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.observation_space = spaces.Dict(
            {
                "z": spaces.Box(-1.0, 1.0, (2,), np.float64),
                "a": spaces.Box(-8.0, 8.0, (1, 1), np.float64),
            }
        )

    def observation(self, obs):
        return {"z": obs[:2].astype(np.float64), "a": obs[2:].reshape(1, 1).astype(np.float64)}


def test_flatten_dict_observation_follows_key_order():
    env = FlattenDictObservation(DictObs(gym.make("Pendulum-v1")), key_order=("z", "missing"))
    assert env.observation_keys == ("z", "a")
    assert env.observation_slices == {"z": slice(0, 2), "a": slice(2, 3)}
    assert env.observation_space == spaces.Box(
        np.array([-1, -1, -8], np.float32), np.array([1, 1, 8], np.float32), dtype=np.float32
    )
    obs, _ = env.reset(seed=0)
    raw, _ = gym.make("Pendulum-v1").reset(seed=0)
    np.testing.assert_allclose(obs, raw, rtol=1e-6)
    assert obs.dtype == np.float32


class NestedDictObs(gym.ObservationWrapper):
    """Pendulum as {"goal": {"y": ..., "x": ...}, "obs": ...}, like Franka Kitchen's goals."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        box = spaces.Box(-8.0, 8.0, (1,), np.float64)
        self.observation_space = spaces.Dict(
            {"obs": box, "goal": spaces.Dict({"y": box, "x": box})}
        )

    def observation(self, obs):
        return {"obs": obs[:1], "goal": {"y": obs[1:2], "x": obs[2:]}}


def test_flatten_dict_observation_flattens_nested_dicts():
    env = FlattenDictObservation(NestedDictObs(gym.make("Pendulum-v1")), key_order=("obs",))
    assert env.observation_keys == ("obs", "goal")
    assert env.observation_slices == {
        "obs": slice(0, 1),
        "goal/x": slice(1, 2),
        "goal/y": slice(2, 3),
        "goal": slice(1, 3),
    }
    obs, _ = env.reset(seed=0)
    raw, _ = gym.make("Pendulum-v1").reset(seed=0)
    np.testing.assert_allclose(obs, raw[[0, 2, 1]], rtol=1e-6)


def test_flatten_dict_observation_default_order_is_the_space_order():
    env = FlattenDictObservation(DictObs(gym.make("Pendulum-v1")))
    assert env.observation_keys == ("a", "z")  # Gymnasium sorts plain dict keys


def test_adapters_reject_unsupported_spaces():
    with pytest.raises(SpaceError, match=r"expects a Dict observation space, received Box"):
        FlattenDictObservation(gym.make("Pendulum-v1"))
    with pytest.raises(SpaceError, match=r"expects a Box observation space, received Dict"):
        Float32Observation(DictObs(gym.make("Pendulum-v1")))


def test_float32_observation_stays_inside_rounded_bounds():
    box = float32_box([0.1], [0.30000000000000004])
    assert box.dtype == np.float32
    assert np.float32(0.30000000000000004) in box.high
    env = Float32Observation(gym.make("Pendulum-v1"))
    obs, _ = env.reset(seed=0)
    assert obs.dtype == np.float32 and obs in env.observation_space


def test_success_info_is_a_float_flag_and_rewards_are_floats():
    env = SuccessInfo(gym.make("Pendulum-v1"), source=lambda env, info: True)
    _, info = env.reset(seed=0)
    assert info["success"] == 1.0
    _, reward, terminated, truncated, info = env.step(env.action_space.sample())
    assert type(reward) is float and type(info["success"]) is float
    assert type(terminated) is bool and type(truncated) is bool
    missing = SuccessInfo(gym.make("Pendulum-v1"), source="is_success")
    assert missing.reset(seed=0)[1]["success"] == 0.0


def test_headless_gl_never_overrides_the_user(monkeypatch):
    monkeypatch.setattr(sys, "platform", "linux")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setenv("MUJOCO_GL", "osmesa")
    monkeypatch.delenv("PYOPENGL_PLATFORM", raising=False)
    assert configure_headless_gl() == {"MUJOCO_GL": "osmesa", "PYOPENGL_PLATFORM": "osmesa"}
    monkeypatch.delenv("MUJOCO_GL")
    monkeypatch.delenv("PYOPENGL_PLATFORM")
    monkeypatch.setenv("DISPLAY", ":0")
    assert configure_headless_gl() == {"MUJOCO_GL": "", "PYOPENGL_PLATFORM": ""}
    monkeypatch.delenv("DISPLAY")
    monkeypatch.setattr(sys, "platform", "darwin")
    assert configure_headless_gl() == {"MUJOCO_GL": "", "PYOPENGL_PLATFORM": ""}
    monkeypatch.setattr(sys, "platform", "linux")
    monkeypatch.setenv("SDL_VIDEODRIVER", "x11")
    assert configure_headless_gl() == {"MUJOCO_GL": "egl", "PYOPENGL_PLATFORM": "egl"}
    assert os.environ["SDL_VIDEODRIVER"] == "x11"  # the user's
    monkeypatch.delenv("SDL_VIDEODRIVER")
    monkeypatch.delenv("MUJOCO_GL")
    monkeypatch.delenv("PYOPENGL_PLATFORM")
    configure_headless_gl()
    assert os.environ["SDL_VIDEODRIVER"] == "dummy"


def test_gymnasium_ids_are_passed_through_unchanged():
    env = make("CartPole-v1", max_episode_steps=20)
    assert type(env.unwrapped).__name__ == "CartPoleEnv"
    assert env.spec.max_episode_steps == 20
    assert env.observation_space == gym.make("CartPole-v1").observation_space


def test_unknown_ids_list_the_known_prefixes():
    with pytest.raises(UnknownEnvError, match=r"unknown env id") as excinfo:
        make("NoSuchEnv-v0")
    for prefix in KNOWN_PREFIXES:
        assert repr(prefix) in str(excinfo.value)
    assert isinstance(excinfo.value, ValueError) and isinstance(excinfo.value, PbRLError)
    with pytest.raises(UnknownEnvError, match=r"expected an env id string"):
        make(3)


@pytest.mark.parametrize(
    ("env_id", "module", "extra"),
    [
        ("dm_control/cheetah-run-v0", "shimmy", "dmc"),
        ("metaworld/button-press-v3", "metaworld.env_dict", "metaworld"),
        ("robosuite/Lift-Panda", "robosuite", "robosuite"),
        ("PointMaze_UMaze-v3", "gymnasium_robotics", "robotics"),
    ],
)
def test_missing_suite_names_the_extra(monkeypatch, env_id, module, extra):
    monkeypatch.setitem(sys.modules, module, None)  # makes `import module` fail
    with pytest.raises(SuiteNotInstalledError, match=rf"pip install -e '\.\[{extra}\]'"):
        make(env_id)
    with pytest.raises(ImportError, match=rf"make\({env_id!r}\)"):
        make(env_id)


@pytest.mark.parametrize(
    "code",
    [
        "env = make('PointMaze_UMaze-v3', render_mode='rgb_array')\nenv.reset(seed=0)\n"
        "assert env.render().shape == (128, 128, 3)\n",
        # dm_control registers its eglTerminate at import, after the first env rendered
        "env = make('metaworld/button-press-v3', render_mode='rgb_array')\nenv.reset(seed=0)\n"
        "env.render()\nother = make('dm_control/cheetah-run-v0')\n",
        # a plain Gymnasium id, made by pbrl_gym's make and returned as is
        "env = make('HalfCheetah-v5', render_mode='rgb_array')\nenv.reset(seed=0)\nenv.render()\n",
    ],
    ids=["robotics", "metaworld-then-dm_control", "gymnasium"],
)
def test_rendering_envs_left_open_exit_quietly(code):
    # MuJoCo's EGL destructors print tracebacks if a context outlives EGL at exit.
    import subprocess

    code = "from pbrl_gym.suites import make\n" + code
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert "EGLError" not in result.stderr and "Exception ignored" not in result.stderr
