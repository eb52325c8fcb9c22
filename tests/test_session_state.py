import gymnasium as gym
import numpy as np

from pbrl_gym import PreferenceEnv, ScriptedTeacher
from pbrl_gym.session_state import load_session_state, session_state


def _env(teacher_seed):
    teacher = ScriptedTeacher(eps_mistake=0.5, seed=teacher_seed)  # every label a coin flip
    env = PreferenceEnv(gym.make("Pendulum-v1"), segment_length=5, teacher=teacher,
                        queries_per_feedback=16, max_feedback=64, reward_updates=1,
                        seed=0)  # fmt: skip
    env.reset(seed=0)
    return env


def test_a_resumed_session_draws_the_teachers_labels_the_uninterrupted_one_would(tmp_path):
    env = _env(teacher_seed=1)
    for _ in range(200):
        env.step(env.action_space.sample())
    env.request_feedback()
    env.save(tmp_path / "checkpoint.pt")
    env.request_feedback()
    second_round = env.preference_data().labels[16:]

    resumed = _env(teacher_seed=1)  # the same command run again, from the checkpoint
    resumed.load(tmp_path / "checkpoint.pt")
    resumed.request_feedback()
    np.testing.assert_array_equal(resumed.preference_data().labels[16:], second_round)


def test_a_state_without_the_teachers_rng_leaves_the_teacher_as_it_is():
    env = _env(teacher_seed=1)
    state = session_state(env.session)
    assert state["teacher_rng"]["bit_generator"] == "PCG64"
    del state["teacher_rng"]  # a checkpoint written before it was kept
    other = _env(teacher_seed=2)
    before = other.session.teacher.rng.bit_generator.state
    load_session_state(other.session, state)
    assert other.session.teacher.rng.bit_generator.state == before
