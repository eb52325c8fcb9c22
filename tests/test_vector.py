from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

from pbrl_gym import ConfigError, PreferenceEnv, PreferenceVectorEnv, ScriptedTeacher, SpaceError


def trained_state(seed=0):
    env = PreferenceEnv(
        gym.make("Pendulum-v1"),
        segment_length=5,
        reward_updates=5,
        teacher=ScriptedTeacher(),
        seed=seed,
    )
    env.reset(seed=0)
    for _ in range(50):
        env.step(env.action_space.sample())
    env.request_feedback(10)
    return env.state_dict()


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
def test_vector_rewards_equal_single_env_rewards(mode):
    n, steps = 4, 230  # crosses Pendulum's 200-step time limit, so autoreset is exercised
    state = trained_state()
    venv = PreferenceVectorEnv(
        gym.make_vec("Pendulum-v1", num_envs=n, vector_kwargs={"autoreset_mode": mode}),
        segment_length=5,
        seed=0,
    )
    venv.load_state_dict(state)
    singles = [PreferenceEnv(gym.make("Pendulum-v1"), segment_length=5, seed=0) for _ in range(n)]
    for s in singles:
        s.load_state_dict(state)
    # each single env takes the trained env's 50 recorded steps; the vector env keeps its own
    loaded = [len(s.session.segments) for s in singles]
    assert loaded == [50] * n and len(venv.session.segments) == 0
    rng = np.random.default_rng(0)
    venv.reset(seed=list(range(n)))
    for i, s in enumerate(singles):
        s.reset(seed=i)
    skip = np.zeros(n, bool)
    for _ in range(steps):
        actions = rng.uniform(-2, 2, (n, 1)).astype(np.float32)
        _, rv, tv, trv, info = venv.step(actions)
        for i, s in enumerate(singles):
            if skip[i]:  # NEXT_STEP: this vector step only reset sub-env i
                assert rv[i] == 0.0
                s.reset()
                continue
            _, r, t, tr, si = s.step(actions[i])
            assert rv[i] == pytest.approx(r, abs=1e-5)
            assert info["true_reward"][i] == pytest.approx(si["true_reward"], abs=1e-5)
            if (t or tr) and mode == AutoresetMode.SAME_STEP:
                s.reset()
        done = np.logical_or(tv, trv)
        skip = done & ~skip if mode == AutoresetMode.NEXT_STEP else np.zeros(n, bool)
    recorded = sum(len(s.session.segments) for s in singles) - sum(loaded)
    assert len(venv.session.segments) == recorded


def test_vector_segments_stay_within_one_sub_env():
    venv = PreferenceVectorEnv(gym.make_vec("Pendulum-v1", num_envs=3), segment_length=6, seed=0)
    venv.reset(seed=0)
    for _ in range(40):
        venv.step(venv.action_space.sample())
    b = venv.query(50, sampler="uniform")
    # Consecutive steps of one pendulum obey its dynamics: cos^2 + sin^2 = 1 and the angular
    # velocity changes smoothly; mixing sub-envs would break the velocity continuity.
    dv = np.abs(np.diff(b.obs0[:, :, 2], axis=1))
    assert dv.max() < 2.0


def test_vector_automatic_feedback_counts_env_steps():
    venv = PreferenceVectorEnv(
        gym.make_vec("Pendulum-v1", num_envs=4),
        segment_length=5,
        teacher=ScriptedTeacher(),
        feedback_every=40,
        queries_per_feedback=5,
        reward_updates=2,
        seed=0,
    )
    venv.reset(seed=0)
    for _ in range(25):  # 100 env steps -> 2 rounds
        venv.step(venv.action_space.sample())
    assert venv.num_feedback == 10


def test_vector_env_type_is_checked():
    with pytest.raises(ConfigError, match="wraps a gymnasium.vector.VectorEnv"):
        PreferenceVectorEnv(gym.make("Pendulum-v1"))


@pytest.mark.parametrize(
    "make",
    [
        lambda: gym.make_vec("Pendulum-v1", num_envs=2),
        lambda: gym.vector.SyncVectorEnv([lambda: gym.make("Pendulum-v1")] * 2),  # no spec
    ],
)
def test_vector_segment_longer_than_the_time_limit_is_refused(make):
    with pytest.raises(ConfigError, match=r"PreferenceVectorEnv: segment_length=201 is longer "
                       r"than the env's time limit of 200 steps \(Pendulum-v1\)"):  # fmt: skip
        PreferenceVectorEnv(make(), segment_length=201)
    assert PreferenceVectorEnv(make(), segment_length=200).session.segment_length == 200


def test_reward_input_normalisation_option_reaches_the_vector_session():
    venv = PreferenceVectorEnv(gym.make_vec("Pendulum-v1", num_envs=2), normalize_inputs=False)
    assert not venv.session.reward_model.config.normalize_inputs
    venv.close()
    venv = PreferenceVectorEnv(gym.make_vec("Pendulum-v1", num_envs=2))
    assert venv.session.reward_model.config.normalize_inputs
    venv.close()


ASYNC = """
import gymnasium as gym
import torch
from pbrl_gym import PreferenceEnv
torch.ones(512, 512) @ torch.ones(512, 512)  # torch's thread pool runs in the parent
env = gym.make_vec("Pendulum-v1", num_envs=2, vectorization_mode="async",
                   wrappers=[lambda e: PreferenceEnv(e, segment_length=5, seed=0)])
env.reset(seed=0)
for _ in range(30):
    obs, rewards, term, trunc, info = env.step(env.action_space.sample())
env.close()
print("stepped", rewards.shape, info["true_reward"].shape)
"""


def test_async_vector_env_with_the_default_context_steps():
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-c", ASYNC], capture_output=True, text=True,
                         timeout=120)  # fmt: skip
    assert out.returncode == 0, out.stderr
    assert "stepped (2,) (2,)" in out.stdout


def test_vector_large_finite_values_are_not_taken_for_non_finite_ones():
    from tests.helpers import GenericTestEnv

    big = gym.spaces.Box(-np.inf, np.inf, (2,), np.float32)

    def make():
        step = lambda e, a: (np.full(2, 3e38, np.float32), 3e38, False, False, {})  # noqa: E731
        return GenericTestEnv(observation_space=big, step_func=step)

    venv = PreferenceVectorEnv(gym.vector.SyncVectorEnv([make, make]), segment_length=4, seed=0)
    venv.reset(seed=0)
    for _ in range(5):
        _, _, _, _, info = venv.step(venv.action_space.sample())
    assert "non_finite" not in info and venv.session.segments.total_steps == 10


def test_one_action_per_sub_env_is_required():
    venv = PreferenceVectorEnv(gym.make_vec("Pendulum-v1", num_envs=2), segment_length=5)
    venv.reset(seed=0)
    with pytest.raises(SpaceError, match=r"expected one action per sub-env \(2\); got 3"):
        venv.step(np.zeros((3, 1), np.float32))


def _ends_at(end):
    """A GenericTestEnv whose episodes are truncated after ``end`` steps."""
    from tests.helpers import GenericTestEnv

    def step(e, a):
        return e.observation_space.sample(), 1.0, False, e.t >= end, {}

    return lambda: GenericTestEnv(step_func=step, max_steps=end)


def test_a_partial_reset_leaves_the_other_sub_envs_episodes_and_pending_autoresets():
    # sub-env 0 ends after 2 steps, 1 and 2 run on; the reset restarts sub-env 2 only
    venv = PreferenceVectorEnv(gym.vector.SyncVectorEnv([_ends_at(2), _ends_at(100),
                               _ends_at(100)]), segment_length=4, seed=0)  # fmt: skip
    venv.reset(seed=0)
    for _ in range(2):
        venv.step(venv.action_space.sample())  # sub-env 0 is done: it autoresets next step
    venv.reset(options={"reset_mask": np.array([False, False, True])})
    before = venv.session.segments.total_steps
    _, rewards, _, _, _ = venv.step(venv.action_space.sample())
    assert rewards[0] == 0.0  # sub-env 0's autoreset step: its action was ignored
    assert venv.session.segments.total_steps == before + 2  # ... and it is not recorded
    for _ in range(2):
        venv.step(venv.action_space.sample())
    # sub-env 1 ran 5 steps in one episode (2 starts of 4 steps); sub-env 0's episodes of 2
    # steps and sub-env 2's 3 steps since its reset hold none
    assert venv.session.segments.num_valid_starts() == 2


@pytest.mark.filterwarnings("ignore:overflow encountered in cast:RuntimeWarning")  # float32 buffer
def test_vector_true_rewards_keep_the_envs_precision():
    from tests.helpers import GenericTestEnv

    rewards = iter([1.0 + 1e-12, 1e39] * 10)

    def make():
        step = lambda e, a: (e.observation_space.sample(), next(rewards), False, False, {})  # noqa: E731
        return GenericTestEnv(step_func=step)

    venv = PreferenceVectorEnv(gym.vector.SyncVectorEnv([make, make]), segment_length=4, seed=0)
    venv.reset(seed=0)
    _, _, _, _, info = venv.step(venv.action_space.sample())
    assert info["true_reward"].dtype == np.float64 and "non_finite" not in info
    assert info["true_reward"].tolist() == [1.0 + 1e-12, 1e39]  # as a single PreferenceEnv's
