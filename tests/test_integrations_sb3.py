from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3 import DQN, SAC

from pbrl_gym import ConfigError, PreferenceEnv, ScriptedTeacher
from pbrl_gym.integrations.sb3 import RelabelCallback, relabel_replay_buffer


def test_sac_buffer_is_relabelled_after_each_reward_update():
    env = PreferenceEnv(
        gym.make("Pendulum-v1"),
        segment_length=10,
        teacher=ScriptedTeacher(),
        feedback_every=150,
        queries_per_feedback=5,
        max_feedback=15,
        reward_updates=5,
        seed=0,
    )
    model = SAC(
        "MlpPolicy",
        env,
        learning_starts=100,
        train_freq=50,
        gradient_steps=1,
        batch_size=32,
        seed=0,
        policy_kwargs={"net_arch": [32, 32]},
    )
    cb = RelabelCallback()  # finds the PreferenceEnv itself
    model.learn(500, callback=cb)
    assert cb.num_relabels == 3 and env.num_feedback == 15
    buf = model.replay_buffer
    obs = buf.observations[: buf.pos, 0]
    acts = model.policy.unscale_action(buf.actions[: buf.pos, 0])  # stored in [-1, 1]
    expected = env.reward_model.predict(obs, acts)
    np.testing.assert_allclose(buf.rewards[: buf.pos, 0], expected, atol=1e-5)


def test_relabel_changes_stored_rewards_for_discrete_actions():
    env = PreferenceEnv(
        gym.make("CartPole-v1"),
        segment_length=5,
        teacher=ScriptedTeacher(),
        reward_updates=5,
        seed=0,
    )
    model = DQN("MlpPolicy", env, learning_starts=1000, seed=0)
    model.learn(200)
    before = model.replay_buffer.rewards[:200, 0].copy()
    env.request_feedback(10)
    relabel_replay_buffer(model, env)
    after = model.replay_buffer.rewards[:200, 0]
    assert not np.allclose(before, after)
    buf = model.replay_buffer
    np.testing.assert_allclose(
        after,
        env.reward_model.predict(buf.observations[:200, 0], buf.actions[:200, 0, 0]),
        atol=1e-5,
    )


def test_callback_without_preference_env_fails_clearly():
    model = SAC("MlpPolicy", gym.make("Pendulum-v1"), learning_starts=10, seed=0)
    with pytest.raises(ConfigError, match="found no PreferenceEnv"):
        model.learn(5, callback=RelabelCallback())


def test_make_vec_env_wrappers_share_one_store(tmp_path):
    from stable_baselines3.common.env_util import make_vec_env

    from pbrl_gym.spaces import space_signature
    from pbrl_gym.store import PreferenceStore

    path = tmp_path / "shared.sqlite"
    kwargs = dict(store=str(path), segment_length=10, teacher=ScriptedTeacher(), feedback_every=60,
                  queries_per_feedback=3, max_feedback=6, reward_updates=2)  # fmt: skip
    venv = make_vec_env("Pendulum-v1", n_envs=2, seed=0, wrapper_class=PreferenceEnv,
                        wrapper_kwargs=kwargs)  # fmt: skip
    venv.reset()
    for _ in range(150):
        venv.step(np.array([venv.action_space.sample() for _ in range(2)]))
    counts = [w.num_feedback for w in venv.envs if isinstance(w, PreferenceEnv)]
    if not counts:  # make_vec_env puts a Monitor outside the wrapper
        counts = [e.env.num_feedback for e in venv.envs]
    assert counts == [6, 6]
    space = gym.make("Pendulum-v1")
    store = PreferenceStore(path, space_signature(space.observation_space, space.action_space),
                            3, 1, 10)  # fmt: skip
    assert len(store.load()) == 12


def _pendulum(seed):
    return PreferenceEnv(gym.make("Pendulum-v1"), segment_length=10, teacher=ScriptedTeacher(),
                         feedback_every=150, queries_per_feedback=5, max_feedback=10,
                         reward_updates=5, seed=seed)  # fmt: skip


def test_each_sub_env_of_a_dummy_vec_env_is_relabelled_by_its_own_model():
    from stable_baselines3.common.vec_env import DummyVecEnv

    envs = [_pendulum(0), _pendulum(1)]
    venv = DummyVecEnv([lambda e=e: e for e in envs])
    model = SAC("MlpPolicy", venv, learning_starts=100, train_freq=50, batch_size=32, seed=0,
                policy_kwargs={"net_arch": [16]})  # fmt: skip
    cb = RelabelCallback()
    model.learn(400, callback=cb)
    assert cb.num_relabels >= 1 and [e.num_feedback for e in envs] == [5, 5]  # 200 steps each
    buf = model.replay_buffer
    for i, env in enumerate(envs):
        acts = model.policy.unscale_action(buf.actions[: buf.pos, i])
        expected = env.reward_model.predict(buf.observations[: buf.pos, i], acts)
        np.testing.assert_allclose(buf.rewards[: buf.pos, i], expected, atol=1e-5)
    other = envs[0].reward_model.predict(
        buf.observations[: buf.pos, 1], model.policy.unscale_action(buf.actions[: buf.pos, 1])
    )
    assert not np.allclose(buf.rewards[: buf.pos, 1], other, atol=1e-3)  # not sub-env 0's


def test_a_subproc_vec_env_is_refused():
    from stable_baselines3.common.vec_env import SubprocVecEnv

    venv = SubprocVecEnv([lambda: _pendulum(0)] * 2, start_method="fork")
    try:
        model = SAC("MlpPolicy", venv, learning_starts=10, seed=0, policy_kwargs={"net_arch": [8]})
        with pytest.raises(ConfigError, match="SubprocVecEnv, whose PreferenceEnvs"):
            model.learn(20, callback=RelabelCallback(_pendulum(0)))
    finally:
        venv.close()


def test_images_stored_channel_first_are_relabelled_in_the_envs_layout():
    from tests.helpers import GenericTestEnv

    space = gym.spaces.Box(0, 255, (36, 36, 3), np.uint8)
    base = GenericTestEnv(observation_space=space, action_space=gym.spaces.Discrete(2))
    env = PreferenceEnv(base, segment_length=5, teacher=ScriptedTeacher(), reward_updates=2, seed=0)
    model = DQN("CnnPolicy", env, buffer_size=300, learning_starts=1000, seed=0)
    model.learn(120)
    env.request_feedback(5)
    relabel_replay_buffer(model, env)
    buf = model.replay_buffer
    assert buf.observations.shape[2:] == (3, 36, 36)  # SB3's VecTransposeImage layout
    obs = np.moveaxis(buf.observations[: buf.pos, 0], 1, -1)
    expected = env.reward_model.predict(obs, buf.actions[: buf.pos, 0].reshape(-1))
    np.testing.assert_allclose(buf.rewards[: buf.pos, 0], expected, atol=1e-5)


@pytest.mark.parametrize(
    "outer, name",
    [
        (
            lambda e: gym.wrappers.RescaleAction(e, np.float32(-0.5), np.float32(0.5)),
            "RescaleAction",
        ),
        (gym.wrappers.NormalizeObservation, "NormalizeObservation"),
    ],
)
def test_a_wrapper_changing_what_sb3_stores_outside_the_preference_env_is_refused(outer, name):
    pref = PreferenceEnv(gym.make("Pendulum-v1"), segment_length=10, seed=0)
    model = SAC("MlpPolicy", outer(pref), learning_starts=10, seed=0,
                policy_kwargs={"net_arch": [8]})  # fmt: skip
    with pytest.raises(ConfigError, match=f"sub-env 0 wraps its PreferenceEnv in {name}, which"):
        model.learn(5, callback=RelabelCallback())
    with pytest.raises(ConfigError, match=f"relabel_replay_buffer: sub-env 0 wraps .* {name}"):
        relabel_replay_buffer(model, pref)


def test_a_model_of_other_spaces_than_the_preference_env_is_refused():
    from stable_baselines3.common.vec_env import DummyVecEnv, VecFrameStack

    pref = PreferenceEnv(gym.make("Pendulum-v1"), segment_length=10, seed=0)
    venv = VecFrameStack(DummyVecEnv([lambda: pref]), n_stack=2)  # stores 2 stacked frames
    model = SAC("MlpPolicy", venv, learning_starts=10, seed=0, policy_kwargs={"net_arch": [8]})
    with pytest.raises(ConfigError, match=r"the model stores observations of Box\(.*\(6,\)"):
        model.learn(5, callback=RelabelCallback())


def test_wrappers_that_pass_observations_and_actions_through_may_sit_outside():
    pref = PreferenceEnv(gym.make("Pendulum-v1"), segment_length=10, teacher=ScriptedTeacher(),
                         feedback_every=60, max_feedback=5, reward_updates=2, seed=0)  # fmt: skip
    env = gym.wrappers.RecordEpisodeStatistics(gym.wrappers.TimeLimit(pref, 50))
    model = SAC("MlpPolicy", env, learning_starts=20, train_freq=20, batch_size=16, seed=0,
                policy_kwargs={"net_arch": [8]})  # fmt: skip
    cb = RelabelCallback()
    model.learn(80, callback=cb)
    assert cb.num_relabels == 1
    buf = model.replay_buffer
    acts = model.policy.unscale_action(buf.actions[: buf.pos, 0])
    expected = pref.reward_model.predict(buf.observations[: buf.pos, 0], acts)
    np.testing.assert_allclose(buf.rewards[: buf.pos, 0], expected, atol=1e-5)
