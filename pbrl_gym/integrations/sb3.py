"""Stable-Baselines3 glue: keep an off-policy replay buffer's rewards in sync with the model.

Requires the ``sb3`` extra (``pip install -e '.[sb3]'`` in the pbrl-gym checkout).

The relabel scores what SB3's replay buffer holds: the observations and actions of the
*outermost* env. They equal what the reward model saw in ``PreferenceEnv.step`` only when no
wrapper between SB3 and the :class:`~pbrl_gym.PreferenceEnv` changes them, so the relabel
refuses (with a :class:`~pbrl_gym.ConfigError`) a PreferenceEnv wrapped in anything but
SB3's ``Monitor`` or Gymnasium's ``TimeLimit``, ``OrderEnforcing``, ``PassiveEnvChecker``,
``RecordEpisodeStatistics`` and ``RecordVideo``, and a model whose spaces are not the
PreferenceEnv's (a ``VecFrameStack``, say). Put observation and action wrappers
(``RescaleAction``, ``NormalizeObservation``, ...) inside it: ``PreferenceEnv(RescaleAction(env,
...))``.

Example:
    >>> import gymnasium as gym
    >>> from stable_baselines3 import SAC
    >>> from pbrl_gym import PreferenceEnv, ScriptedTeacher
    >>> from pbrl_gym.integrations.sb3 import RelabelCallback
    >>> env = PreferenceEnv(gym.make("Pendulum-v1"), segment_length=10, teacher=ScriptedTeacher(),
    ...                     feedback_every=100, max_feedback=20, reward_updates=5, seed=0)
    >>> model = SAC("MlpPolicy", env, learning_starts=50, seed=0)
    >>> _ = model.learn(200, callback=RelabelCallback(env))
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np

from pbrl_gym._api import PreferenceAPI, find_preference_env
from pbrl_gym.env import PreferenceEnv
from pbrl_gym.errors import ConfigError, SuiteNotInstalledError

try:
    from stable_baselines3.common.buffers import DictReplayBuffer, ReplayBuffer
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.monitor import Monitor
except ImportError as exc:  # pragma: no cover - exercised only without the extra
    raise SuiteNotInstalledError(
        "pbrl_gym.integrations.sb3 needs Stable-Baselines3: pip install -e '.[sb3]' in the "
        "pbrl-gym checkout"
    ) from exc

__all__ = [
    "PASS_THROUGH_WRAPPERS",
    "RelabelCallback",
    "check_relabel_inputs",
    "find_preference_env",
    "relabel_replay_buffer",
]

PASS_THROUGH_WRAPPERS: tuple[type, ...] = (
    Monitor,
    gym.wrappers.TimeLimit,
    gym.wrappers.OrderEnforcing,
    gym.wrappers.PassiveEnvChecker,
    gym.wrappers.RecordEpisodeStatistics,
    gym.wrappers.RecordVideo,
)
"""Wrappers that may sit outside a PreferenceEnv: they pass observations and actions through."""


def relabel_replay_buffer(model: Any, pref_env: PreferenceEnv | Sequence[PreferenceEnv]) -> int:
    """Overwrite the rewards of ``model.replay_buffer`` with the current learned reward.

    Box actions are stored by SB3 rescaled to [-1, 1]; they are mapped back to the env's bounds
    before prediction, so relabelled rewards equal what ``pref_env.step`` would return. Images
    that SB3 stored channel-first (``VecTransposeImage``) are turned back to the env's layout.
    That holds only for a PreferenceEnv that is the outermost wrapper (but for
    :data:`PASS_THROUGH_WRAPPERS`) of the model's env, and whose spaces are the model's; others
    are refused.

    Args:
        model: An SB3 off-policy algorithm.
        pref_env: The wrapper whose reward model relabels every column of the buffer, or one
            wrapper per sub-env (column ``i`` relabelled by sub-env ``i``'s model).

    Returns:
        The number of transitions relabelled.

    Raises:
        ConfigError: A PreferenceEnv inside a wrapper that may change observations or actions,
            or of other spaces than the model's (the relabelled rewards would be of inputs the
            reward model never scored).
    """
    buf = model.replay_buffer
    if not isinstance(buf, ReplayBuffer | DictReplayBuffer):
        raise ConfigError(
            f"relabel_replay_buffer needs an SB3 ReplayBuffer or DictReplayBuffer; got "
            f"{type(buf).__name__}"
        )
    n_envs = buf.n_envs
    envs = list(pref_env) if isinstance(pref_env, Sequence) else [pref_env] * n_envs
    if len(envs) != n_envs:
        raise ConfigError(
            f"relabel_replay_buffer: expected one PreferenceEnv or {n_envs} (one per sub-env "
            f"of the buffer); got {len(envs)}"
        )
    check_relabel_inputs(model, envs, "relabel_replay_buffer")
    size = buf.buffer_size if buf.full else buf.pos
    if size == 0:
        return 0
    for i, env in enumerate(envs):
        acts = buf.actions[:size, i]
        if isinstance(env.action_space, gym.spaces.Box):
            acts = model.policy.unscale_action(acts)
        else:
            acts = acts.reshape(-1)
        if isinstance(buf.observations, dict):
            obs = {k: _env_layout(v[:size, i], env.observation_space[k])
                   for k, v in buf.observations.items()}  # fmt: skip
        else:
            obs = _env_layout(buf.observations[:size, i], env.observation_space)
        buf.rewards[:size, i] = env.reward_model.relabel(obs, acts).astype(np.float32)
    return size * n_envs


def check_relabel_inputs(model: Any, envs: Sequence[Any], who: str) -> None:
    """Raise :class:`~pbrl_gym.ConfigError` unless what ``model`` stores is what the
    PreferenceEnvs ``envs`` scored: no wrapper but :data:`PASS_THROUGH_WRAPPERS` outside the
    PreferenceEnv of any sub-env of the model's env, and the model's spaces those of each env."""
    venv = model.get_env()
    for i, sub in enumerate(_sub_envs(venv) if venv is not None else []):
        outer = _wrappers_outside(sub)
        if outer:
            allowed = ", ".join(w.__name__ for w in PASS_THROUGH_WRAPPERS)
            raise ConfigError(
                f"{who}: sub-env {i} wraps its PreferenceEnv in {', '.join(outer)}, which may "
                "change the observations or actions SB3 stores, so the relabelled rewards would "
                "be of inputs the reward model never scored. Put those wrappers inside it, e.g. "
                f"PreferenceEnv({outer[-1]}(env, ...)); only {allowed} may sit outside."
            )
    for env in {id(e): e for e in envs}.values():
        if not (
            _stored_like(env.observation_space, model.observation_space)
            and env.action_space == model.action_space
        ):
            raise ConfigError(
                f"{who}: the model stores observations of {model.observation_space} and actions "
                f"of {model.action_space}; the PreferenceEnv scores {env.observation_space} and "
                f"{env.action_space}. Relabel with the PreferenceEnv of the model's env, with no "
                "wrapper that changes observations or actions (VecFrameStack, "
                "VecExtractDictObs, ...) outside it."
            )


def _sub_envs(venv: Any) -> list[Any]:
    """The Gymnasium envs of an SB3 VecEnv (none for a SubprocVecEnv's, out of reach)."""
    from stable_baselines3.common.vec_env.base_vec_env import VecEnvWrapper

    while isinstance(venv, VecEnvWrapper):
        venv = venv.venv
    return list(getattr(venv, "envs", []))


def _wrappers_outside(env: Any) -> list[str]:
    """Names of the wrappers outside the PreferenceEnv of ``env`` that may change observations
    or actions, outermost first (none when ``env`` holds no PreferenceEnv)."""
    names = []
    while env is not None and not isinstance(env, PreferenceAPI):
        if type(env) not in PASS_THROUGH_WRAPPERS:
            names.append(type(env).__name__)
        env = getattr(env, "env", None)
    return names if env is not None else []


def _stored_like(space: gym.Space, stored: gym.Space) -> bool:
    """Whether SB3 stores observations of ``space`` as ``stored``: the same space, or images
    that ``VecTransposeImage`` made channel-first."""
    if isinstance(space, gym.spaces.Dict) and isinstance(stored, gym.spaces.Dict):
        return list(space.spaces) == list(stored.spaces) and all(
            _stored_like(s, stored[k]) for k, s in space.spaces.items()
        )
    if space == stored:
        return True
    if isinstance(space, gym.spaces.Box) and isinstance(stored, gym.spaces.Box):
        shape = tuple(space.shape)
        return (
            len(shape) == 3
            and stored.shape == (shape[2], shape[0], shape[1])
            and (space.dtype == stored.dtype)
        )
    return False


def _env_layout(obs: np.ndarray, space: gym.Space) -> np.ndarray:
    """Stored observations ``(N, ...)`` in the layout of ``space``: Discrete ones flat, and
    images that SB3's ``VecTransposeImage`` stored channel-first back to ``(H, W, C)``."""
    if isinstance(space, gym.spaces.Discrete):
        return obs.reshape(-1)
    shape = tuple(space.shape or ())
    if len(shape) == 3 and obs.shape[1:] == (shape[2], shape[0], shape[1]) != shape:
        return np.moveaxis(obs, 1, -1)
    return obs


class RelabelCallback(BaseCallback):
    """Relabel the replay buffer after every reward model update.

    The update is noticed through :meth:`PreferenceEnv.on_reward_update`; the relabel runs at the
    next callback step, when the transition of the updating step is already in the buffer.

    Args:
        pref_env: The wrapper whose reward model to use (or one per sub-env); found in the
            training env if omitted: with a DummyVecEnv of several PreferenceEnvs, each one's
            model relabels its own sub-env's transitions. A SubprocVecEnv is refused: its
            wrappers, and the reward models that learn in them, live in other processes.
        verbose: SB3 verbosity.

    Raises:
        ConfigError: When training starts, for a SubprocVecEnv, an algorithm without a replay
            buffer, or a PreferenceEnv whose observations or actions differ from those SB3
            stores (see :func:`check_relabel_inputs`).
    """

    def __init__(
        self, pref_env: PreferenceEnv | Sequence[PreferenceEnv] | None = None, verbose: int = 0
    ) -> None:
        super().__init__(verbose)
        self.pref_env = pref_env
        self._pending = False
        self._fresh = False
        self._last: dict[str, float] = {}
        self.num_relabels = 0
        self._distinct: list[PreferenceEnv] = []

    def _init_callback(self) -> None:
        from stable_baselines3.common.vec_env import SubprocVecEnv
        from stable_baselines3.common.vec_env.base_vec_env import VecEnvWrapper

        venv = self.training_env
        while isinstance(venv, VecEnvWrapper):
            venv = venv.venv
        if isinstance(venv, SubprocVecEnv):
            raise ConfigError(
                "RelabelCallback: the training env is a SubprocVecEnv, whose PreferenceEnvs (and "
                "the reward models that learn in them) live in worker processes this callback "
                "cannot reach; use a DummyVecEnv, or one PreferenceEnv"
            )
        if not hasattr(self.model, "replay_buffer"):
            raise ConfigError(
                f"RelabelCallback needs an off-policy algorithm with a replay buffer; got "
                f"{type(self.model).__name__}"
            )
        if self.pref_env is None:
            found = [find_preference_env(e) for e in getattr(venv, "envs", [venv])]
            if not any(found):
                raise ConfigError(
                    "RelabelCallback found no PreferenceEnv in the training env; pass it: "
                    "RelabelCallback(pref_env)"
                )
            if not all(found):
                raise ConfigError(
                    f"RelabelCallback: {sum(map(bool, found))} of the {len(found)} sub-envs are "
                    "PreferenceEnvs; expected all of them (or pass pref_env=...)"
                )
            unique = {id(e) for e in found}
            self.pref_env = found[0] if len(unique) == 1 else found
        envs = self.pref_env if isinstance(self.pref_env, Sequence) else [self.pref_env]
        check_relabel_inputs(self.model, envs, "RelabelCallback")
        self._distinct = list({id(e): e for e in envs}.values())
        for env in self._distinct:
            env.on_reward_update(self._on_update)

    def _on_update(self, info: dict[str, float]) -> None:
        # Fired inside env.step(): SB3 stores that step's transition only after the callback's
        # on_step, so the relabel waits for the next step (or the end of the rollout).
        self._pending = True
        self._fresh = True
        self._last = info

    def _relabel(self) -> None:
        self._pending = False
        n = relabel_replay_buffer(self.model, self.pref_env)
        self.num_relabels += 1
        self.logger.record("pbrl/relabelled", n)
        self.logger.record("pbrl/reward_accuracy", self._last.get("accuracy", float("nan")))
        self.logger.record("pbrl/labels", sum(e.num_feedback for e in self._distinct))

    def _on_step(self) -> bool:
        if self._pending and not self._fresh:
            self._relabel()
        self._fresh = False
        return True

    def _on_rollout_end(self) -> None:
        if self._pending:
            self._relabel()
