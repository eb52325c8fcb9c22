"""Per-step state recording during training, replayed through a renderer for queried segments.

Frames are needed only for the segments a person is asked about, so training records the
smallest thing that can reproduce a frame later and renders on demand:

* :class:`MujocoState` (Gymnasium MuJoCo, Meta-World and anything whose ``unwrapped`` holds a
  ``mujoco.MjModel`` ``model`` and ``MjData`` ``data``): ``qpos``, ``qvel``, mocap poses and
  ``time`` per step (19 float64 numbers for HalfCheetah), restored into a second env made with
  ``render_mode="rgb_array"`` and drawn there;
* :class:`PhysicsState` (dm_control through shimmy): ``physics.get_state()`` and ``time``;
* :class:`GridState` (the bundled Sokoban): its cell grid, drawn with its own tile renderer;
* :class:`FrameState` (any other env made with ``render_mode="rgb_array"``): a small copy of
  each rendered frame, the fallback for envs that cannot restore a state.

:class:`StepRecorder` keeps one state per env step in a ring, indexed by the segment buffer's
global step index, so a segment id (its first step's index) finds its states.

Example:
    >>> import gymnasium as gym
    >>> env = gym.make("InvertedPendulum-v5")
    >>> adapter = state_adapter(env, lambda: gym.make("InvertedPendulum-v5",
    ...                         render_mode="rgb_array", width=64, height=64))
    >>> rec = StepRecorder(adapter, capacity=100)
    >>> _ = env.reset(seed=0)
    >>> for t in range(5):
    ...     rec.record(t)
    ...     _ = env.step(env.action_space.sample())
    >>> rec.states(0, 5).shape
    (5, 5)
    >>> adapter.render(rec.states(0, 2)).shape
    (2, 64, 64, 3)
    >>> adapter.close()
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

import gymnasium as gym
import numpy as np

from pbrl_gym.errors import ConfigError, QueryError

__all__ = [
    "StateAdapter",
    "MujocoState",
    "PhysicsState",
    "GridState",
    "FrameState",
    "state_adapter",
    "restores_state",
    "StepRecorder",
    "EpisodeTape",
]

RenderEnvFactory = Callable[[], gym.Env]


class StateAdapter(Protocol):
    """Captures a step's state from the training env and turns states into frames."""

    state_dim: int
    dtype: np.dtype

    def capture(self) -> np.ndarray:
        """The training env's current state, ``(state_dim,)``."""
        ...

    def render(self, states: np.ndarray) -> np.ndarray:
        """``(T, state_dim)`` states -> ``(T, H, W, 3)`` uint8 frames."""
        ...

    def close(self) -> None: ...


def _fast_mujoco_render(env: gym.Env) -> None:
    """Turn off shadows and reflections of a Gymnasium MuJoCo renderer (several times faster
    on a CPU renderer, and clips stay readable)."""
    import mujoco

    renderer = getattr(env.unwrapped, "mujoco_renderer", None)
    if renderer is None:
        return
    viewer = renderer._get_viewer(env.unwrapped.render_mode)
    viewer.scn.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
    viewer.scn.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0


class _RenderEnv:
    """A lazily built render env (built in the thread that renders: GL contexts are per thread)."""

    def __init__(self, factory: RenderEnvFactory) -> None:
        self.factory = factory
        self.env: gym.Env | None = None

    def get(self) -> gym.Env:
        if self.env is None:
            env = self.factory()
            if getattr(env, "render_mode", None) != "rgb_array":
                raise ConfigError(
                    "render env factory: expected an env made with render_mode='rgb_array'; got "
                    f"render_mode={getattr(env, 'render_mode', None)!r}. Pass "
                    "render_mode='rgb_array' to gym.make in the factory."
                )
            env.reset(seed=0)
            self.env = env
        return self.env

    def close(self) -> None:
        if self.env is not None:
            self.env.close()
            self.env = None


class MujocoState:
    """``qpos``, ``qvel``, mocap poses and ``time`` of a MuJoCo-based env.

    Args:
        env: The training env (any wrapper chain over an env with ``model``/``data``).
        render_env: Makes the env frames are drawn in (same model, ``render_mode="rgb_array"``).
    """

    dtype = np.dtype(np.float64)

    def __init__(self, env: gym.Env, render_env: RenderEnvFactory) -> None:
        u = env.unwrapped
        self._data, m = u.data, u.model
        self._sizes = (m.nq, m.nv, m.nmocap * 3, m.nmocap * 4)
        self.state_dim = int(sum(self._sizes) + 1)
        self._render = _RenderEnv(render_env)
        self._fast = False

    def capture(self) -> np.ndarray:
        d = self._data
        return np.concatenate(
            (d.qpos, d.qvel, d.mocap_pos.reshape(-1), d.mocap_quat.reshape(-1), [d.time])
        )

    def render(self, states: np.ndarray) -> np.ndarray:
        import mujoco

        env = self._render.get()
        if not self._fast:
            env.render()  # builds the viewer
            _fast_mujoco_render(env)
            self._fast = True
        u = env.unwrapped
        nq, nv, nmp, nmq = self._sizes
        cut = np.cumsum([nq, nv, nmp, nmq])
        frames = []
        for s in np.asarray(states, np.float64):
            qpos, qvel, mp, mq, t = np.split(s, cut)
            u.data.qpos[:], u.data.qvel[:] = qpos, qvel
            if nmp:
                u.data.mocap_pos[:] = mp.reshape(-1, 3)
                u.data.mocap_quat[:] = mq.reshape(-1, 4)
            u.data.time = float(t[0])
            mujoco.mj_forward(u.model, u.data)
            frames.append(np.asarray(env.render(), np.uint8))
        return np.stack(frames)

    def close(self) -> None:
        self._render.close()


class PhysicsState:
    """``physics.get_state()`` and ``time`` of a dm_control env wrapped by shimmy."""

    dtype = np.dtype(np.float64)

    def __init__(self, env: gym.Env, render_env: RenderEnvFactory) -> None:
        self._physics = env.unwrapped._env.physics
        self.state_dim = int(self._physics.get_state().shape[0] + 1)
        self._render = _RenderEnv(render_env)

    def capture(self) -> np.ndarray:
        return np.concatenate((self._physics.get_state(), [self._physics.data.time]))

    def render(self, states: np.ndarray) -> np.ndarray:
        env = self._render.get()
        physics = env.unwrapped._env.physics
        frames = []
        for s in np.asarray(states, np.float64):
            with physics.reset_context():
                physics.set_state(s[:-1])
            physics.data.time = float(s[-1])
            frames.append(np.asarray(env.render(), np.uint8))
        return np.stack(frames)

    def close(self) -> None:
        self._render.close()


class GridState:
    """The cell grid of the bundled Sokoban env, drawn with its tile renderer."""

    dtype = np.dtype(np.int8)

    def __init__(self, env: gym.Env) -> None:
        self._env = env.unwrapped
        self._shape = tuple(self._env._grid.shape)
        self.state_dim = int(np.prod(self._shape))

    def capture(self) -> np.ndarray:
        return self._env._grid.reshape(-1).astype(np.int8)

    def render(self, states: np.ndarray) -> np.ndarray:
        from pbrl_gym.envs.sokoban.render import render_frame

        grids = np.asarray(states, np.int64).reshape(-1, *self._shape)
        return np.stack([render_frame(g) for g in grids])

    def close(self) -> None:
        pass


class FrameState:
    """Fallback: a downscaled copy of ``env.render()`` per step (the env cannot restore states).

    Args:
        env: The training env, made with ``render_mode="rgb_array"`` (reset here once if it
            was not yet, to learn the frame size).
        max_side: Frames are subsampled (every k-th pixel) until their longer side is at most
            this; a 480x480 frame at 96 is 27 KiB per step, so keep the recorder's capacity small.
    """

    dtype = np.dtype(np.uint8)

    def __init__(self, env: gym.Env, max_side: int = 96) -> None:
        if getattr(env, "render_mode", None) != "rgb_array":
            raise ConfigError(
                f"FrameState: {env} cannot restore its state, so frames are recorded while it "
                f"runs, which needs render_mode='rgb_array'; got {env.render_mode!r}. Make the "
                "env with gym.make(..., render_mode='rgb_array')."
            )
        self._env = env
        try:
            frame = np.asarray(env.render())
        except gym.error.ResetNeeded:  # not reset yet: reset once to learn the frame size
            env.reset()
            frame = np.asarray(env.render())
        self._k = max(1, int(np.ceil(max(frame.shape[:2]) / max_side)))
        self._shape = frame[:: self._k, :: self._k].shape
        self.state_dim = int(np.prod(self._shape))

    def capture(self) -> np.ndarray:
        frame = np.asarray(self._env.render(), np.uint8)[:: self._k, :: self._k]
        return frame.reshape(-1)

    def render(self, states: np.ndarray) -> np.ndarray:
        return np.asarray(states, np.uint8).reshape(-1, *self._shape)

    def close(self) -> None:
        pass


def state_adapter(env: gym.Env, render_env: RenderEnvFactory | None = None) -> StateAdapter:
    """Pick how to record ``env``'s steps for replay (see the module docstring).

    Args:
        env: The training env (after ``reset()`` for :class:`FrameState`).
        render_env: Factory of a ``render_mode="rgb_array"`` twin of ``env``; default: ``env``'s
            registered spec remade with ``render_mode="rgb_array"`` at 192x192 pixels.

    Raises:
        ConfigError: If the env can neither restore its state nor render frames.
    """
    if render_env is None:
        render_env = _spec_factory(env)
    kind = _state_kind(env)
    if kind == "grid":
        return GridState(env)
    if kind == "mujoco":
        return MujocoState(env, render_env)
    if kind == "physics":
        return PhysicsState(env, render_env)
    return FrameState(env)


def _state_kind(env: gym.Env) -> str:
    u = env.unwrapped
    if hasattr(u, "_grid") and type(u).__name__ == "SokobanEnv":
        return "grid"
    if hasattr(u, "model") and hasattr(u, "data") and hasattr(u.data, "qpos"):
        return "mujoco"
    if hasattr(getattr(u, "_env", None), "physics"):
        return "physics"
    return "frames"


def restores_state(env: gym.Env) -> bool:
    """Whether :func:`state_adapter` replays ``env`` from restored states (MuJoCo, DMControl,
    Sokoban) rather than from frames recorded while it runs (which need
    ``render_mode="rgb_array"``)."""
    return _state_kind(env) != "frames"


def _spec_factory(env: gym.Env, size: int = 192) -> RenderEnvFactory:
    spec = env.unwrapped.spec or env.spec

    def make() -> gym.Env:
        if spec is None:
            raise ConfigError(
                f"state replay: {env.unwrapped} has no registered spec to remake it with "
                "render_mode='rgb_array'; pass render_env=lambda: gym.make(..., "
                "render_mode='rgb_array')."
            )
        kwargs = dict(spec.kwargs) | {"render_mode": "rgb_array"}
        try:  # Gymnasium MuJoCo envs take a frame size; others may not
            return gym.make(spec.id, **(kwargs | {"width": size, "height": size}))
        except TypeError:
            return gym.make(spec.id, **kwargs)

    return make


class StepRecorder:
    """A ring of per-step states indexed by global step index.

    Args:
        adapter: What to capture per step.
        capacity: Steps kept (the segment buffer's capacity is a good choice).
    """

    def __init__(self, adapter: StateAdapter, capacity: int) -> None:
        if capacity < 1:
            raise ConfigError(f"StepRecorder: expected capacity >= 1; got {capacity}.")
        self.adapter = adapter
        self.capacity = int(capacity)
        self._states = np.zeros((self.capacity, adapter.state_dim), adapter.dtype)
        self._index = np.full(self.capacity, -1, np.int64)

    @property
    def nbytes(self) -> int:
        """Memory held by the ring."""
        return int(self._states.nbytes + self._index.nbytes)

    def record(self, step: int) -> None:
        """Capture the env's state before the action of global step ``step``."""
        i = step % self.capacity
        self._states[i] = self.adapter.capture()
        self._index[i] = step

    def states(self, start: int, length: int) -> np.ndarray:
        """``(length, state_dim)`` states of steps ``start .. start + length - 1``.

        Raises:
            QueryError: If a step was never recorded or has been overwritten.
        """
        steps = np.arange(start, start + length)
        i = steps % self.capacity
        if not np.array_equal(self._index[i], steps):
            raise QueryError(
                f"StepRecorder.states({start}, {length}): steps no longer recorded (the ring "
                f"keeps the last {self.capacity}); raise the recorder's capacity."
            )
        return self._states[i].copy()


class EpisodeTape(gym.Wrapper):
    """Record every ``every``-th state of the first episode after :meth:`arm` (for a short
    video of an evaluation episode); does nothing until armed.

    Args:
        env: The evaluation env.
        every: Env steps between two recorded states.
        max_frames: Most states kept per episode.
        frame_size: Side of the rendered frames (MuJoCo envs).

    Example:
        >>> tape = EpisodeTape(gym.make("pbrl/Sokoban-Push-5x5-1-v0"), every=2)
        >>> tape.arm()
        >>> _ = tape.reset(seed=0)
        >>> for a in range(4):
        ...     _ = tape.step(a)
        >>> tape.frames().shape
        (2, 80, 80, 3)
    """

    def __init__(
        self, env: gym.Env, every: int = 10, max_frames: int = 100, frame_size: int = 96
    ) -> None:
        super().__init__(env)
        if every < 1 or max_frames < 1:
            raise ConfigError(
                f"EpisodeTape: expected every >= 1 and max_frames >= 1; got {every}, {max_frames}."
            )
        self.every, self.max_frames, self.frame_size = int(every), int(max_frames), frame_size
        self._adapter: StateAdapter | None = None
        self._usable = True
        self._armed = self._recording = False
        self._states: list[np.ndarray] = []
        self._t = 0

    def arm(self) -> None:
        """Record the next episode (from the next ``reset``)."""
        self._armed, self._recording, self._states, self._t = True, False, [], 0

    def reset(self, **kwargs):  # noqa: ANN003, ANN201 - gymnasium's signature
        out = self.env.reset(**kwargs)
        self._recording, self._armed = self._armed, False
        if self._recording and self._adapter is None and self._usable:
            try:
                self._adapter = state_adapter(self.env, _spec_factory(self.env, self.frame_size))
            except ConfigError:
                self._usable = False  # neither restorable nor rendering: no video
        self._recording = self._recording and self._adapter is not None
        return out

    def step(self, action):  # noqa: ANN001, ANN201 - gymnasium's signature
        if self._recording and self._t % self.every == 0 and len(self._states) < self.max_frames:
            self._states.append(self._adapter.capture())
        self._t += 1
        return self.env.step(action)

    def frames(self) -> np.ndarray | None:
        """``(F, H, W, 3)`` uint8 frames of the recorded episode, or None if none was."""
        if not self._states:
            return None
        return self._adapter.render(np.stack(self._states))

    def close(self) -> None:
        if self._adapter is not None:
            self._adapter.close()
        super().close()
