from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env

from pbrl_gym import (
    ConfigError,
    FeedbackError,
    PreferenceEnv,
    PreferenceVectorEnv,
    QueryError,
    ScriptedTeacher,
    SpaceError,
    StoreError,
)
from tests.helpers import GenericTestEnv, LineWorld


def small(env, **kw):
    kw.setdefault("segment_length", 5)
    kw.setdefault("reward_updates", 5)
    kw.setdefault("seed", 0)
    return PreferenceEnv(env, **kw)


def run(env, steps, seed=0):
    obs, _ = env.reset(seed=seed)
    env.action_space.seed(seed)  # the same segments on every run
    out = []
    for i in range(steps):
        obs, r, term, trunc, info = env.step(env.action_space.sample())
        out.append((r, info))
        if term or trunc:
            obs, _ = env.reset(seed=seed + i + 1)
    return out


@pytest.mark.parametrize(
    "make",
    [
        lambda: gym.make("Pendulum-v1"),  # Box obs, Box act
        lambda: gym.make("CartPole-v1"),  # Box obs, Discrete act
        lambda: gym.make("FrozenLake-v1"),  # Discrete obs (one-hot), Discrete act
        lambda: gym.make("Hopper-v5"),  # MuJoCo, terminating
        lambda: GenericTestEnv(  # Dict obs, Box act
            observation_space=gym.spaces.Dict(
                {"pos": gym.spaces.Box(-1, 1, (2,), np.float32), "mode": gym.spaces.Discrete(3)}
            )
        ),
    ],
    ids=["box-box", "box-discrete", "discrete-discrete", "mujoco", "dict-box"],
)
def test_check_env_passes_on_wrapped_envs(make, monkeypatch):
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    env = small(make())
    # MuJoCo's "human" render mode needs a display, which CI has not.
    check_env(env, skip_render_check="human" in env.metadata.get("render_modes", []))


def test_true_reward_passes_through_and_learned_reward_is_the_model():
    raw = gym.make("Pendulum-v1")
    env = small(gym.make("Pendulum-v1"))
    raw.reset(seed=3)
    obs, _ = env.reset(seed=3)
    for _ in range(20):
        a = env.action_space.sample()
        _, r_raw, *_ = raw.step(a)
        prev = obs
        obs, r, _, _, info = env.step(a)
        assert isinstance(r, float)
        assert info["true_reward"] == pytest.approx(float(r_raw))
        expected = env.reward_model.predict(prev[None], a[None])[0]
        assert r == pytest.approx(float(expected), abs=1e-6)
        assert r != pytest.approx(info["true_reward"])


def test_query_shapes_and_samplers():
    env = small(gym.make("CartPole-v1"))
    with pytest.raises(QueryError, match="0 complete segment"):
        env.query(2)
    run(env, 60)
    for sampler in ("uniform", "disagreement", "entropy", "mixed", "recent"):
        b = env.query(4, sampler=sampler)
        assert b.obs0.shape == (4, 5, 4) and b.act0.shape == (4, 5, 2)  # one-hot actions
        assert b.obs1.shape == (4, 5, 4) and b.act1.shape == (4, 5, 2)
        assert b.true_rewards0.shape == (4, 5) and b.true_rewards1.shape == (4, 5)
    ids = np.concatenate([env.query(3).ids, env.query(3).ids])
    assert len(set(ids.tolist())) == 6
    for bad in ("best", "", ["uniform"]):
        with pytest.raises(ConfigError, match="sampler must be one of"):
            env.query(2, sampler=bad)
    for bad in (0, -5, 2.5, True):
        with pytest.raises(QueryError, match=r"query\(window\): expected None or an int"):
            env.session.query(2, window=bad)


def test_disagreement_sampler_picks_the_most_disputed_candidates():
    env = small(gym.make("Pendulum-v1"), ensemble_size=5)
    run(env, 100)
    b = env.query(5, sampler="disagreement")
    from pbrl_gym.reward_model import step_features

    def std(batch):
        p = env.reward_model.pair_probabilities(
            step_features(batch.obs0, batch.act0, batch.absorbing0),
            step_features(batch.obs1, batch.act1, batch.absorbing1),
        )
        return p.std(0)

    uniform = env.query(200, sampler="uniform")
    assert std(b).min() >= np.quantile(std(uniform), 0.7)


def test_entropy_sampler_picks_the_most_uncertain_candidates():
    from pbrl_gym.reward_model import step_features
    from pbrl_gym.sampling import entropy_score

    env = small(gym.make("Pendulum-v1"), ensemble_size=5)
    run(env, 100)

    def entropy(batch):
        return entropy_score(env.reward_model.pair_probabilities(
            step_features(batch.obs0, batch.act0, batch.absorbing0),
            step_features(batch.obs1, batch.act1, batch.absorbing1),
        ))  # fmt: skip

    picked, uniform = env.query(5, sampler="entropy"), env.query(200, sampler="uniform")
    assert entropy(picked).min() >= np.quantile(entropy(uniform), 0.7)


def test_give_feedback_validates_labels_and_skips_nan():
    env = small(gym.make("Pendulum-v1"))
    run(env, 50)
    b = env.query(4)
    with pytest.raises(FeedbackError, match="got 3 labels for a batch of 4"):
        env.give_feedback(b, [0, 1, 0.5])
    with pytest.raises(FeedbackError, match="label at index 2 is 0.7"):
        env.give_feedback(b, [0, 1, 0.7, 1])
    with pytest.raises(ValueError, match="index 0"):  # FeedbackError is a ValueError
        env.give_feedback(b, [2, 1, 0, 1])
    assert env.give_feedback(b, [0.0, math.nan, 0.5, 1.0]) == 3
    assert env.num_feedback == 3
    with pytest.raises(
        FeedbackError, match="4 of these pairs were already given feedback \(labelled, or skipped"
    ):
        env.give_feedback(b, [0, 0, 0, 0])
    info = env.train_reward()
    assert {"loss", "accuracy"} <= info.keys()


def test_automatic_mode_spends_the_budget_and_fires_callbacks():
    seen = []
    env = small(
        gym.make("Pendulum-v1"),
        teacher=ScriptedTeacher(seed=0),
        feedback_every=40,
        queries_per_feedback=4,
        max_feedback=10,
    )
    env.on_reward_update(seen.append)
    run(env, 400)
    assert env.num_queries == 10 and env.num_feedback == 10
    assert len(seen) == 3 and all("accuracy" in s for s in seen)


def test_untrained_reward_changes_after_training():
    env = small(gym.make("Pendulum-v1"), teacher=ScriptedTeacher(seed=0))
    run(env, 100)
    x = np.zeros((1, 3), np.float32)
    a = np.zeros((1, 1), np.float32)
    before = env.reward_model.predict(x, a)
    env.request_feedback(10)
    assert env.reward_model.predict(x, a) != pytest.approx(before)


def test_bad_configuration_is_reported():
    with pytest.raises(ConfigError, match="automatic feedback needs a teacher"):
        PreferenceEnv(gym.make("Pendulum-v1"), feedback_every=10)
    with pytest.raises(ConfigError, match=r"PreferenceConfig.margin: expected \[0, 0.5\); got 0.7"):
        PreferenceEnv(gym.make("Pendulum-v1"), margin=0.7)
    with pytest.raises(QueryError, match="at least one stored label"):
        PreferenceEnv(gym.make("Pendulum-v1")).train_reward()


def test_same_seed_gives_identical_learned_rewards():
    def rewards(seed):
        env = small(
            gym.make("Pendulum-v1"),
            teacher=ScriptedTeacher(seed=1),
            seed=seed,
            feedback_every=50,
            max_feedback=20,
        )
        env.action_space.seed(0)
        return np.array([r for r, _ in run(env, 200)])

    a, b, c = rewards(7), rewards(7), rewards(8)
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)


def test_termination_learned_reward_makes_reaching_the_goal_worth_it():
    """On a goal task with a step cost, learned rewards must not teach avoiding the end."""
    env = PreferenceEnv(
        LineWorld(goal=6, max_steps=30),
        segment_length=8,
        teacher=ScriptedTeacher(seed=0),
        sampler="uniform",
        seed=0,
    )
    rng = np.random.default_rng(0)
    for ep in range(120):
        env.reset(seed=ep)
        p_right = rng.uniform(0.3, 1.0)
        done = False
        while not done:
            _, _, term, trunc, _ = env.step(int(rng.random() < p_right))
            done = term or trunc
    for _ in range(6):
        env.request_feedback(25)
    xs = np.linspace(-1, 5 / 6, 12, dtype=np.float32)[:, None]
    for a in (0, 1):
        r = env.reward_model.predict(xs, np.full(len(xs), a))
        assert (r < 0).all(), f"steps must cost relative to the absorbing end; got {r}"
    # The learned return of walking straight to the goal beats dawdling until the time limit.
    straight = env.reward_model.predict(np.arange(6, dtype=np.float32)[:, None] / 6, np.ones(6))
    dawdle_x = np.array([0, 1] * 15, dtype=np.float32)[:, None] / 6
    dawdle = env.reward_model.predict(dawdle_x, np.array([1, 0] * 15))
    assert straight.sum() > dawdle.sum()


def test_step_before_reset_is_an_error():
    env = small(gym.make("Pendulum-v1"))
    with pytest.raises(Exception, match="before reset"):
        env.step(env.action_space.sample())


def test_queries_avoid_comparing_a_segment_with_itself():
    env = small(gym.make("Pendulum-v1"))
    run(env, 12)  # 8 possible segments: random pairs would often repeat one
    for sampler in ("uniform", "disagreement"):
        b = env.query(4, sampler=sampler)
        assert (b.segment_ids0 != b.segment_ids1).all()


def test_semi_supervised_reward_learning_trains_on_recorded_segments(tmp_path):
    with pytest.raises(ConfigError, match="crop_steps=5 leaves nothing of segments of 5 steps"):
        small(gym.make("Pendulum-v1"), crop_steps=5)
    store = tmp_path / "labels.sqlite"
    # A threshold of 0.6 that some recorded pairs pass after 10 labels (at 0.9 none does yet).
    env = small(gym.make("Pendulum-v1"), teacher=ScriptedTeacher(seed=0), crop_steps=2,
                pseudo_label_threshold=0.6, store=store)  # fmt: skip
    assert env.reward_model.config.crop_steps == 2
    run(env, 100)
    info = env.request_feedback(10)
    assert 0.0 < info["pseudo_labelled"] <= 1.0 and info["num_feedback"] == 10
    env.close()
    # Reopened on its store before any step, the model retrains with the labelled segments
    # re-paired as the unlabelled ones.
    again = small(gym.make("Pendulum-v1"), pseudo_label_threshold=0.6, store=store)
    assert again.num_feedback == 10 and again.session.last_train_info["pseudo_labelled"] > 0
    again.close()


def _nan_after(k, where):
    """A step function whose observation (or reward) turns NaN from step ``k`` on."""

    def step(env, action):
        obs = np.zeros(3, np.float32)
        reward = 1.0
        if env.t >= k:
            if where == "obs":
                obs[1] = np.nan
            else:
                reward = float("nan")
        return obs, reward, False, env.t >= 20, {}

    return step


@pytest.mark.parametrize(
    ("reward", "info", "match"),
    [
        (np.array([1.0, -0.5]), {}, r"reward must be one real number; got ndarray of shape \(2,\)"),
        (None, {}, "reward must be one real number; got NoneType"),
        (1.0, None, "step info must be a dict; got None"),
    ],
)
def test_rewards_and_infos_of_the_wrong_kind_are_named(reward, info, match):
    env = PreferenceEnv(GenericTestEnv(step_func=lambda e, a: (np.zeros(3, np.float32), reward,
                                                               False, False, info)))  # fmt: skip
    env.reset(seed=0)
    with pytest.raises(SpaceError, match=match):
        env.step(env.action_space.sample())


@pytest.mark.parametrize("where", ["obs", "reward"])
def test_non_finite_steps_are_refused_at_the_step(where):
    env = PreferenceEnv(GenericTestEnv(step_func=_nan_after(5, where)), segment_length=4, seed=0)
    env.reset(seed=0)
    what = "observation" if where == "obs" else r"reward \(nan\)"
    with pytest.raises(SpaceError, match=f"gave a non-finite \\(NaN or inf\\) {what} at step"):
        for _ in range(10):
            env.step(env.action_space.sample())


def test_non_finite_steps_can_be_skipped_and_never_reach_the_reward_model():
    env = PreferenceEnv(
        GenericTestEnv(step_func=_nan_after(6, "obs")),
        segment_length=4, reward_updates=3, non_finite="skip", seed=0,
    )  # fmt: skip
    for episode in range(6):
        env.reset(seed=episode)
        for _ in range(20):
            _, r, _, truncated, info = env.step(env.action_space.sample())
            assert math.isfinite(r)
            if truncated:
                break
    assert info["non_finite"] is True and r == 0.0
    batch = env.query(8)
    assert np.isfinite(batch.obs0).all() and np.isfinite(batch.obs1).all()
    env.give_feedback(batch, ScriptedTeacher().label(batch))
    info = env.train_reward()
    assert math.isfinite(info["loss"])
    assert np.isfinite(env.reward_model.input_mean).all()


def test_large_finite_values_are_not_taken_for_non_finite_ones():
    big = gym.spaces.Box(-np.inf, np.inf, (2,), np.float32)
    step = lambda e, a: (np.full(2, 3e38, np.float32), 3e38, False, e.t >= 20, {})  # noqa: E731
    env = PreferenceEnv(GenericTestEnv(observation_space=big, step_func=step),
                        segment_length=4, seed=0)  # fmt: skip
    env.reset(seed=0)
    for _ in range(5):
        _, _, _, _, info = env.step(env.action_space.sample())  # their sum overflows float32
    assert "non_finite" not in info and env.session.segments.total_steps == 5


def test_segment_longer_than_the_time_limit_is_refused():
    with pytest.raises(ConfigError, match="segment_length=300 is longer than the env's time limit "
                                          r"of 200 steps \(Pendulum-v1\)"):  # fmt: skip
        PreferenceEnv(gym.make("Pendulum-v1"), segment_length=300)


def test_a_segment_length_no_episode_reaches_is_warned_about():
    env = PreferenceEnv(GenericTestEnv(max_steps=10), segment_length=15)
    with pytest.warns(UserWarning, match="5 episodes ended and none held a complete segment"):
        for episode in range(6):
            env.reset(seed=episode)
            for _ in range(10):
                env.step(env.action_space.sample())


def test_bad_settings_and_query_arguments_are_refused():
    with pytest.raises(ConfigError, match="segment_length: expected an int >= 1; got 2.5"):
        PreferenceEnv(gym.make("Pendulum-v1"), segment_length=2.5)
    with pytest.raises(ConfigError, match="has no setting 'segment_lenght' .*'segment_length'"):
        PreferenceEnv(gym.make("Pendulum-v1"), segment_lenght=5)
    env = small(gym.make("Pendulum-v1"))
    run(env, 40)
    for bad in (2.5, "3", 0, True):
        with pytest.raises(QueryError, match=r"query\(n\): expected an int n >= 1"):
            env.query(bad)
    with pytest.raises(QueryError, match=r"query\(100000\): at most 10000 pairs per call"):
        env.query(100_000)
    short = small(gym.make("Pendulum-v1"))
    run(short, 8)  # 4 segments of 5 steps: 6 distinct pairs
    with pytest.raises(QueryError, match="only 4 complete segments are recorded, so at most 6"):
        short.query(7)
    b = short.query(6, sampler="uniform")
    pairs = {tuple(sorted(p)) for p in zip(b.segment_ids0, b.segment_ids1, strict=True)}
    assert len(pairs) == 6  # no pair repeated


def test_labels_that_are_not_numbers_are_refused():
    env = small(gym.make("Pendulum-v1"))
    run(env, 40)
    batch = env.query(2)
    for bad in (["a", 0.0], [None, 1.0], [True, 0.0]):
        with pytest.raises(FeedbackError, match="label at index 0 is .*; expected 0.0"):
            env.give_feedback(batch, bad)
    assert env.num_feedback == 0


def test_a_batch_from_another_wrapper_is_refused_and_changes_nothing(tmp_path):
    store = tmp_path / "s.sqlite"
    a = small(gym.make("Pendulum-v1"), store=store)
    b = small(gym.make("Pendulum-v1"), store=store)
    other = small(gym.make("MountainCarContinuous-v0"))
    for env in (a, b, other):
        run(env, 40)
    with pytest.raises(FeedbackError, match="drawn by another wrapper of the same env"):
        a.give_feedback(b.query(2), [0.0, 1.0])
    with pytest.raises(FeedbackError, match="drawn by another env or segment length"):
        a.give_feedback(other.query(2), [0.0, 1.0])
    assert a.num_feedback == 0 and len(a.session.store.load()) == 0
    batch = a.query(2)
    assert a.give_feedback(batch, [0.0, 1.0]) == 2  # its own batch still goes in
    assert b.give_feedback(b.query(2), [1.0, 1.0]) == 2  # and the sibling's own
    reopened = small(gym.make("Pendulum-v1"), store=store)
    assert reopened.num_feedback == 4


def _walk_line_world(env):
    """20 episodes of a right-leaning random walk on ``env``'s LineWorld."""
    rng = np.random.default_rng(0)
    for episode in range(20):
        env.reset(seed=episode)
        for _ in range(30):
            _, _, terminated, truncated, _ = env.step(int(rng.random() < 0.6))
            if terminated or truncated:
                break


def test_queries_include_a_terminal_segment_whenever_one_was_recorded():
    # LineWorld ends when the goal is reached: a few episodes reach it, most do not.
    env = PreferenceEnv(LineWorld(goal=4, max_steps=30), segment_length=6, seed=0)
    _walk_line_world(env)
    assert env.session.segments.num_terminal_starts() > 0
    for _ in range(10):  # while no labelled pair holds a terminal segment, every batch does
        b = env.query(2, sampler="uniform")
        assert b.absorbing0.any() or b.absorbing1.any()
    env.give_feedback(b, ScriptedTeacher().label(b))
    stored = env.preference_data()
    assert stored.absorbing0.any() or stored.absorbing1.any()
    # Then queries are drawn as the sampler draws them.
    plain = [env.query(2, sampler="uniform") for _ in range(20)]
    assert not all(p.absorbing0.any() or p.absorbing1.any() for p in plain)
    off = PreferenceEnv(LineWorld(goal=4, max_steps=30), segment_length=6, seed=0,
                        terminal_segments=False)  # fmt: skip
    _walk_line_world(off)
    batches = [off.query(2, sampler="uniform") for _ in range(20)]
    assert not all(b.absorbing0.any() or b.absorbing1.any() for b in batches)


def test_rendering_leaves_no_egl_tracebacks_at_interpreter_exit():
    import os
    import subprocess
    import sys

    code = (
        "import gymnasium as gym\n"
        "from pbrl_gym import PreferenceEnv\n"
        "env = PreferenceEnv(gym.make('HalfCheetah-v5', render_mode='rgb_array', width=32,"
        " height=32))\n"
        "env.reset(seed=0)\n"
        "print(env.render().shape)\n"
    )
    run_env = {**os.environ, "MUJOCO_GL": "egl", "PYOPENGL_PLATFORM": "egl"}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120, env=run_env)  # fmt: skip
    assert out.returncode == 0 and "(32, 32, 3)" in out.stdout, out.stderr
    assert "Exception ignored" not in out.stderr and "Traceback" not in out.stderr, out.stderr


def _trained(env_id="Pendulum-v1", **kw):
    env = small(gym.make(env_id), teacher=ScriptedTeacher(), feedback_every=40, max_feedback=8,
                queries_per_feedback=4, **kw)  # fmt: skip
    run(env, 90)
    assert env.num_feedback == 8
    return env


def test_save_and_load_carry_the_learned_reward_and_the_labels(tmp_path):
    env = _trained()
    path = tmp_path / "prefs.pt"
    env.save(path)
    assert path.exists() and not (tmp_path / "prefs.pt.tmp").exists()
    other = small(gym.make("Pendulum-v1"), seed=5)
    obs = np.random.default_rng(0).uniform(-1, 1, (20, 3)).astype(np.float32)
    act = np.random.default_rng(1).uniform(-2, 2, (20, 1)).astype(np.float32)
    assert not np.allclose(other.reward_model.predict(obs, act), env.reward_model.predict(obs, act))
    other.load(path)
    np.testing.assert_array_equal(
        other.reward_model.predict(obs, act), env.reward_model.predict(obs, act)
    )
    assert other.num_feedback == 8
    np.testing.assert_array_equal(other.preference_data().labels, env.preference_data().labels)


@pytest.mark.parametrize(
    "make, match",
    [
        (lambda: small(gym.make("CartPole-v1")), r"saved from an env with observation_space=Box"),
        (lambda: small(gym.make("Pendulum-v1"), segment_length=6), r"segment_length=5; this env"),
        (
            lambda: small(gym.make("Pendulum-v1"), ensemble_size=2),
            r"RewardModel.load_state_dict: the saved ensemble's weights have shapes",
        ),  # fmt: skip
    ],
)
def test_a_state_that_does_not_fit_is_refused_and_changes_nothing(tmp_path, make, match):
    path = tmp_path / "prefs.pt"
    _trained().save(path)
    env = make()
    before = [p.detach().clone() for p in env.reward_model.net.parameters()]
    with pytest.raises(StoreError, match=match):
        env.load(path)
    assert env.num_feedback == 0
    after = env.reward_model.net.parameters()
    assert all(torch.equal(a, b) for a, b in zip(before, after, strict=True))


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"margin": "0.1"}, r"PreferenceConfig.margin: expected a number; got '0.1' \(str\)"),
        ({"reward_lr": True}, r"PreferenceConfig.reward_lr: expected a number; got True"),
        ({"early_stop_accuracy": "0.9"}, r"early_stop_accuracy: expected None or a number"),
        ({"pseudo_label_weight": math.inf}, r"pseudo_label_weight: expected a finite number"),
        ({"reward_hidden_sizes": 64}, r"reward_hidden_sizes: expected a sequence of widths"),
        ({"sampler": ["uniform"]}, r"PreferenceConfig.sampler: expected a name"),
        ({"config": {"margin": 0.1}}, r"config expected a PreferenceConfig or None; got dict"),
        ({"teacher": ScriptedTeacher}, r"expected an instance; got the class ScriptedTeacher"),
        ({"seed": -1}, r"seed expected None or an int >= 0; got -1"),
        ({"seed": 1.5}, r"seed expected None or an int >= 0; got 1.5"),
        ({"store": 5}, r"store expected a file path \(str or Path\) or None; got 5"),
    ],
)
def test_values_of_the_wrong_type_get_clear_errors(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        PreferenceEnv(gym.make("Pendulum-v1"), **kwargs)


def test_numpy_scalars_are_taken_as_numbers():
    env = PreferenceEnv(gym.make("Pendulum-v1"), margin=np.float32(0.1),
                        segment_length=np.int64(5), seed=np.int64(3))  # fmt: skip
    cfg = env.session.config
    assert type(cfg.margin) is float and type(cfg.segment_length) is int
    assert cfg.segment_length == 5 and cfg.margin == pytest.approx(0.1)


def test_an_env_id_in_place_of_an_env_is_refused():
    with pytest.raises(ConfigError, match=r"PreferenceEnv wraps a gymnasium.Env; got str"):
        PreferenceEnv("Pendulum-v1")


@pytest.mark.parametrize(
    "state, match",
    [
        ({"a": 1}, r"expected a state written by state_dict\(\) or save\(\); got \['a'\]"),
        ([1, 2], r"got list, without \['reward_model'"),
    ],
)
def test_loading_something_that_is_not_a_saved_state_changes_nothing(tmp_path, state, match):
    env = small(gym.make("Pendulum-v1"))
    path = tmp_path / "x.pt"
    torch.save(state, path)
    before = [p.detach().clone() for p in env.reward_model.net.parameters()]
    with pytest.raises(StoreError, match=match):
        env.load(path)
    partial = {**_trained().state_dict()}
    del partial["pairs"]  # the reward model is fine, the rest is missing: still nothing loaded
    with pytest.raises(StoreError, match=r"without \['pairs'\]"):
        env.load_state_dict(partial)
    after = env.reward_model.net.parameters()
    assert all(torch.equal(a, b) for a, b in zip(before, after, strict=True))
    path.write_bytes(b"not a torch file")
    with pytest.raises(StoreError, match=r"expected a file written by save\(\); it cannot be read"):
        env.load(path)
    with pytest.raises(FileNotFoundError):
        env.load(tmp_path / "missing.pt")
    with pytest.raises(FileNotFoundError, match=r"no folder .*nope.*; create it first"):
        env.save(tmp_path / "nope" / "x.pt")


def test_a_teacher_giving_the_wrong_number_of_labels_is_named():
    class Short:
        def label(self, batch):
            return np.zeros(len(batch) - 1)

    env = small(gym.make("Pendulum-v1"), teacher=Short())
    run(env, 40)
    with pytest.raises(FeedbackError, match=r"the teacher Short.label\(\) returned labels of "
                                            r"shape \(2,\) for 3 pairs"):  # fmt: skip
        env.request_feedback(3)
    assert env.num_queries == 0


def test_a_wrapper_with_a_store_says_why_it_cannot_be_copied(tmp_path):
    import copy
    import pickle

    env = small(gym.make("Pendulum-v1"), store=tmp_path / "s.sqlite")
    for attempt in (copy.deepcopy, pickle.dumps):
        with pytest.raises(StoreError, match="an open SQLite connection cannot be pickled"):
            attempt(env)
    env.close()


@pytest.mark.parametrize("teacher", [123, None, ["a"], ("a", 5, "b", "c")])
def test_teacher_names_must_be_one_name_or_one_per_pair(teacher):
    env = small(gym.make("Pendulum-v1"))
    run(env, 40)
    batch = env.query(4)
    with pytest.raises(FeedbackError, match="expected teacher to be one name"):
        env.give_feedback(batch, [0, 1, 0, 1], teacher=teacher)
    assert env.give_feedback(batch, [0, 1, 0, 1], teacher=["a", "b", "a", "b"]) == 4
    assert env.preference_data().teachers == ("a", "b", "a", "b")


def test_pairs_of_another_shape_are_refused_before_the_store(tmp_path):
    import dataclasses

    env = small(gym.make("Pendulum-v1"), store=tmp_path / "s.sqlite")
    run(env, 40)
    batch = env.query(2)
    narrow = dataclasses.replace(batch, obs0=batch.obs0[..., :2], obs1=batch.obs1[..., :2])
    with pytest.raises(
        FeedbackError, match=r"expected obs0 of shape \(2, 5, 3\) .*got \(2, 5, 2\)"
    ):
        env.give_feedback(narrow, [0, 1])
    assert env.give_feedback(batch, [0, 1]) == 2  # the pairs were not marked as labelled
    env.close()
    again = small(gym.make("Pendulum-v1"), store=tmp_path / "s.sqlite")  # the store still opens
    assert again.num_feedback == 2
    again.close()


def test_a_state_with_damaged_pairs_is_refused():
    env = small(gym.make("Pendulum-v1"))
    state = env.state_dict()
    state["pairs"] = {k: v for k, v in state["pairs"].items() if k != "labels"}
    with pytest.raises(StoreError, match="the state's pairs are damaged"):
        env.load_state_dict(state)


@pytest.mark.parametrize("action", ["left", None, [[0.1, 0.2], [0.3]]])
def test_actions_that_are_not_numbers_are_named_with_the_space(action):
    env = small(gym.make("Pendulum-v1"))
    env.reset(seed=0)
    with pytest.raises(SpaceError, match=r"expected numbers for Box\(-2.0, 2.0, \(1,\), float32\)"):
        env.step(action)
    venv = PreferenceVectorEnv(gym.make_vec("Pendulum-v1", num_envs=2), segment_length=5)
    venv.reset(seed=0)
    with pytest.raises(SpaceError, match=r"expected a batch of numeric actions for Box\(-2.0"):
        venv.step(["left", "right"])
