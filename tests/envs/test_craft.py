from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import pbrl_gym.envs
from pbrl_gym.envs import CRAFT_IDS
from pbrl_gym.envs.craft import TASKS, CraftEnv, Site, Task, best_return, solve
from pbrl_gym.envs.craft.dynamics import (
    BACK,
    BLOCK,
    BODY,
    DROP,
    EMPTY,
    FOLD,
    FOLDED,
    FOOT,
    FORWARD,
    LEFT,
    LIFT,
    RIGHT,
    ROTATE_LEFT,
    STOP,
    UNFOLD,
)
from pbrl_gym.errors import ConfigError, SpaceError

STRIP = TASKS["StripShaped"]
TWO = TASKS["SimpleTwoStory"]


def _site(task, blocks=(), slopes=(), car=(0, 0, 0), extra=()):
    """A site with level-0 blocks/folded slopes, plus ``extra`` cells ``(x, y, z, what, dir)``."""
    site = Site.from_layout(task, blocks, slopes, car)
    for x, y, z, what, d in extra:
        site.cells[x, y, z] = what
        site.dirs[x, y, z] = d
    return site


def _ramp_site(car=(2, 0, 0)):
    """Two-Story's ramp built: block at (2, 3, 0), body (2, 2, 0) and foot (2, 1, 0), foot -y."""
    return _site(TWO, blocks=[(2, 3)], car=car, extra=[(2, 2, 0, BODY, 3), (2, 1, 0, FOOT, 3)])


def _no_mid_air(site):
    levels = site.cells.shape[2]
    for z in range(1, levels):
        above = site.cells[:, :, z] != EMPTY
        assert np.all(site.cells[:, :, z - 1][above] == BLOCK)


def test_ids_registered_with_time_limit_and_spaces():
    assert pbrl_gym.envs.CRAFT_IDS == CRAFT_IDS
    assert CRAFT_IDS == (
        "pbrl/Craft-StripShaped-v0",
        "pbrl/Craft-BlockShaped-v0",
        "pbrl/Craft-SimpleTwoStory-v0",
    )
    for env_id in CRAFT_IDS:
        env = gym.make(env_id)
        assert env.spec.max_episode_steps == 100
        assert env.action_space == gym.spaces.Discrete(11)
        assert env.observation_space == gym.spaces.Box(0.0, 1.0, (444,), np.float32)
        image = gym.make(env_id, observation="image")
        assert image.observation_space.shape == (16, 50, 3)
    pbrl_gym.envs.register_envs()  # a second registration is a no-op


@pytest.mark.parametrize("env_id", CRAFT_IDS)
@pytest.mark.parametrize("observation", ["grid", "image"])
def test_check_env_passes(env_id, observation):
    env = gym.make(env_id, observation=observation, render_mode="rgb_array")
    check_env(env.unwrapped, skip_render_check=False)


def test_grid_observation_encodes_the_site():
    env = CraftEnv("SimpleTwoStory")
    obs, _ = env.reset(seed=3)
    site = env.site
    n = site.cells.size
    occ = obs[: 4 * n].reshape(4, 4, 3, 4)
    for what in (BLOCK, FOLDED, BODY, FOOT):
        np.testing.assert_array_equal(occ[..., what - 1], (site.cells == what).astype(np.float32))
    car = obs[8 * n : 9 * n].reshape(4, 4, 3)
    assert car.sum() == 1.0 and car[site.x, site.y, site.z] == 1.0
    tail = obs[9 * n :]
    assert tail[site.yaw] == 1.0 and tail[:4].sum() == 1.0
    assert tail[4] == 1.0  # carries nothing
    assert env.observation_space.contains(obs)


def test_random_start_is_deterministic_per_seed_and_varies_across_seeds():
    a, b = CraftEnv("BlockShaped"), CraftEnv("BlockShaped")
    starts = set()
    for seed in range(20):
        oa, _ = a.reset(seed=seed)
        ob, _ = b.reset(seed=seed)
        np.testing.assert_array_equal(oa, ob)
        starts.add(oa.tobytes())
        assert a.site.parts_built(a.task) == 0
        rng = np.random.default_rng(seed)
        for action in rng.integers(0, 11, 50):
            oa, ra, *_ = a.step(int(action))
            ob, rb, *_ = b.step(int(action))
            np.testing.assert_array_equal(oa, ob)
            assert ra == rb
    assert len(starts) == 20


def test_craftenv_layout_is_the_fixed_start():
    env = CraftEnv("StripShaped", layout="craftenv")
    env.reset(seed=0)
    blocks = {tuple(c) for c in np.argwhere(env.site.cells == BLOCK)}
    assert blocks == {(1, 0, 0), (2, 1, 0), (1, 2, 0), (2, 3, 0)}
    assert (env.site.x, env.site.y, env.site.z) == (1, 1, 0)


def test_reward_against_hand_computed_values():
    env = CraftEnv("StripShaped", layout="craftenv")  # car (1, 1), a block at (1, 0)
    env.reset(seed=0)
    rewards = [env.step(a)[1] for a in (BACK, LIFT, RIGHT, RIGHT, DROP, LIFT, DROP, STOP)]
    #           under the block, lift, carry to (3, 0), drop: +1; lift it off: -1; back: +1
    assert rewards == [0.0, 0.0, 0.0, 0.0, 1.0, -1.0, 1.0, 0.0]
    # completing the blueprint pays the part and the completion bonus, and terminates
    site = _site(STRIP, blocks=[(3, 0), (3, 1), (3, 2)], car=(3, 3, 0))
    site.load = BLOCK
    env.reset(options={"site": site})
    obs, reward, terminated, truncated, info = env.step(DROP)
    assert (reward, terminated, truncated) == (9.0, True, False)
    assert info == {"parts_built": 4, "success": 1.0, "is_success": True}


def test_reward_weights_are_options():
    env = CraftEnv("StripShaped", part_reward=2.0, complete_reward=0.0)
    site = _site(STRIP, blocks=[(3, 0), (3, 1), (3, 2)], car=(3, 3, 0))
    site.load = BLOCK
    env.reset(options={"site": site})
    assert env.step(DROP)[1:3] == (2.0, True)


def test_a_block_is_never_placed_or_left_in_mid_air():
    env = CraftEnv("SimpleTwoStory")
    # on a ramp the car cannot drop what it carries
    site = _ramp_site()
    site.load = BLOCK
    env.reset(options={"site": site})
    env.step(FORWARD)  # onto the foot
    assert env.site.on_ramp
    _, reward, *_ = env.step(DROP)
    assert env.site.load == BLOCK and reward == 0.0
    assert env.site.cells[2, 1, 1] == EMPTY and env.site.cells[2, 1, 0] == FOOT
    # a block with another on top cannot be lifted away from under it
    stack = _site(TWO, blocks=[(0, 0)], car=(0, 0, 0), extra=[(0, 0, 1, BLOCK, -1)])
    env.reset(options={"site": stack})
    env.step(LIFT)
    assert env.site.load == EMPTY and env.site.cells[0, 0, 0] == BLOCK
    # no sequence of actions ever leaves an object without a block beneath it
    for seed in range(30):
        env.reset(seed=seed)
        rng = np.random.default_rng(seed)
        for action in rng.integers(0, 11, 100):
            env.step(int(action))
            _no_mid_air(env.site)
        plan_env = CraftEnv("SimpleTwoStory")
        plan_env.reset(seed=seed)
        for action in solve(plan_env.site, plan_env.task):
            plan_env.step(action)
            _no_mid_air(plan_env.site)


def test_a_car_cannot_climb_a_layer_without_a_slope():
    env = CraftEnv("StripShaped")
    # a two-block stack at (1, 0): driving into it goes under it, never on top
    stack = _site(TWO, blocks=[(1, 0)], car=(0, 0, 0), extra=[(1, 0, 1, BLOCK, -1)])
    env.reset(options={"site": stack})
    env.step(RIGHT)
    assert (env.site.x, env.site.z) == (1, 0)
    # the car never leaves level 0 on a task without slopes
    for seed in range(30):
        env.reset(seed=seed)
        rng = np.random.default_rng(seed)
        for action in rng.integers(0, 11, 100):
            env.step(int(action))
            assert env.site.z == 0
    # a loaded car cannot drive into (under) a block
    blocked = _site(STRIP, blocks=[(1, 0)], car=(0, 0, 0))
    blocked.load = BLOCK
    env.reset(options={"site": blocked})
    env.step(RIGHT)
    assert (env.site.x, env.site.y) == (0, 0)


def test_a_slope_carries_the_car_up_and_down_one_level():
    env = CraftEnv("SimpleTwoStory")
    env.reset(options={"site": _ramp_site()})
    poses = []
    for _ in range(3):
        env.step(FORWARD)
        poses.append((env.site.x, env.site.y, env.site.z, env.site.on_ramp))
    assert poses == [(2, 1, 0, True), (2, 2, 0, True), (2, 3, 1, False)]
    for action in (FORWARD, LEFT, RIGHT):  # off the top block: no floor at level 1, refused
        env.step(action)
        assert (env.site.x, env.site.y, env.site.z) == (2, 3, 1)
    for _ in range(3):
        env.step(BACK)
    assert (env.site.x, env.site.y, env.site.z, env.site.on_ramp) == (2, 0, 0, False)
    # on a ramp the car moves only along it; the foot is entered only from its low end
    env.reset(options={"site": _ramp_site()})
    env.step(FORWARD)
    assert env.step(RIGHT)[0].tobytes() == env.step(STOP)[0].tobytes()
    side = _ramp_site(car=(1, 1, 0))
    env.reset(options={"site": side})
    env.step(RIGHT)
    assert (env.site.x, env.site.y) == (1, 1)
    # the ramp needs a block at its top: without it the car stays on the body
    no_top = _ramp_site()
    no_top.cells[2, 3, 0] = EMPTY
    env.reset(options={"site": no_top})
    for _ in range(3):
        env.step(FORWARD)
    assert (env.site.y, env.site.z, env.site.on_ramp) == (2, 0, True)


def test_fold_unfold_and_carried_slope_turns_with_the_car():
    env = CraftEnv("SimpleTwoStory")
    env.reset(options={"site": _site(TWO, slopes=[(1, 1, 0)], car=(1, 1, 0))})
    env.step(LIFT)
    assert env.site.load == FOLDED and env.site.load_dir == 0
    env.step(ROTATE_LEFT)
    assert env.site.load_dir == 1 and env.site.yaw == 1
    env.step(DROP)
    env.step(UNFOLD)
    assert env.site.cells[1, 1, 0] == BODY and env.site.cells[1, 2, 0] == FOOT
    assert env.site.dirs[1, 2, 0] == 1
    env.step(FOLD)
    assert env.site.cells[1, 1, 0] == FOLDED and env.site.cells[1, 2, 0] == EMPTY
    # unfolding needs a free, supported cell for the foot
    env.reset(options={"site": _site(TWO, blocks=[(2, 1)], slopes=[(1, 1, 0)], car=(1, 1, 0))})
    env.step(UNFOLD)
    assert env.site.cells[1, 1, 0] == FOLDED


@pytest.mark.parametrize("name", sorted(TASKS))
def test_solver_builds_every_task_for_its_best_return(name):
    for layout, seeds in (("random", range(25)), ("craftenv", [0])):
        env = gym.make(f"pbrl/Craft-{name}-v0", layout=layout)
        for seed in seeds:
            env.reset(seed=seed)
            plan = solve(env.unwrapped.site, env.unwrapped.task)
            assert len(plan) <= env.spec.max_episode_steps
            total, terminated = 0.0, False
            for a in plan:
                _, r, terminated, truncated, _ = env.step(a)
                total += r
                assert not truncated
            assert terminated and total == best_return(TASKS[name]) == 12.0


@pytest.mark.parametrize(
    ("name", "seed"),
    [("BlockShaped", 62), ("SimpleTwoStory", 96), ("SimpleTwoStory", 191),
     ("SimpleTwoStory", 208), ("SimpleTwoStory", 226)],
)  # fmt: skip
def test_solver_builds_starts_where_the_nearest_object_or_first_order_is_walled_in(name, seed):
    # the fixed placement order of the first solver stopped on these random starts
    env = gym.make(f"pbrl/Craft-{name}-v0")
    env.reset(seed=seed)
    total, terminated = 0.0, False
    for a in solve(env.unwrapped.site, env.unwrapped.task):
        _, r, terminated, truncated, _ = env.step(a)
        total += r
        assert not truncated
    assert terminated and total == 12.0


def test_solver_refuses_a_start_it_does_not_handle():
    site = _site(STRIP, blocks=[(0, 1)], car=(0, 0, 0))
    site.load = BLOCK
    with pytest.raises(ConfigError, match=r"solve: expected a start with an empty car"):
        solve(site, STRIP)


def test_render_shape_dtype_and_layers():
    env = CraftEnv("SimpleTwoStory", render_mode="rgb_array", tile=24)
    env.reset(options={"site": _ramp_site()})
    for _ in range(3):
        env.step(FORWARD)  # the car is now on level 1
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.shape == (96, 24 * 12 + 2 * 12, 3)
    panel = 4 * 24 + 12
    car_px = frame[0 * 24 + 12, panel + 2 * 24 + 12]  # level 1, cell (2, 3), centre
    block_px = frame[0 * 24 + 12, 2 * 24 + 12]  # level 0, cell (2, 3), centre
    assert tuple(car_px) != tuple(block_px)
    assert tuple(block_px) == (150, 90, 40)
    image = CraftEnv("SimpleTwoStory", observation="image")
    obs, _ = image.reset(seed=0)
    assert obs.dtype == np.float32 and obs.shape == (16, 50, 3)
    assert image.observation_space.contains(obs)
    with pytest.warns(UserWarning, match="without a render_mode"):
        assert CraftEnv("StripShaped").render() is None


def _image(env, site):
    return env.reset(options={"site": site})[0]


def _carried_and_under_slopes():
    """The car at (2, 2) carrying a slope pointing -y or +x, then standing on a folded slope
    pointing -y or +x on the blueprint cell (2, 2, 0)."""
    sites = []
    for d in (3, 0):
        site = _site(TWO, car=(2, 2, 0))
        site.load, site.load_dir = FOLDED, d
        sites.append(site)
    return sites + [_site(TWO, slopes=[(2, 2, d)], car=(2, 2, 0)) for d in (3, 0)]


def test_image_observation_tells_apart_states_that_behave_differently():
    env = CraftEnv("SimpleTwoStory", observation="image")
    pairs = _carried_and_under_slopes()
    pairs.append(_site(TWO, car=(2, 2, 0)))
    # the car under a slope body, entered from the side (off the ramp) or on the ramp
    ramp = [_ramp_site(car=(2, 2, 0)) for _ in range(2)]
    ramp[1].on_ramp = True
    pairs += ramp
    images = [_image(env, site).tobytes() for site in pairs]
    assert len(set(images)) == len(images)
    # and they behave differently: dropping and unfolding the carried slope pays 2 or 1
    rewards = []
    for site in pairs[:2]:
        env.reset(options={"site": site})
        rewards.append(env.step(DROP)[1] + env.step(UNFOLD)[1])
    assert rewards == [2.0, 1.0]


def test_image_observation_is_a_function_of_the_dynamic_state():
    """Random play around scripted builds: no two states that behave differently share an
    image (the heading of a car carrying a slope is the one thing left out, and no rule reads
    it: a carried slope's own direction is drawn)."""

    def state(site):
        k = list(site.key())
        if site.load == FOLDED:
            k[5] = None  # the car's heading
        return tuple(k)

    env, rng, seen = CraftEnv("SimpleTwoStory", observation="image"), np.random.default_rng(0), {}
    for seed in range(8):
        env.reset(seed=seed)
        start, plan = env.site.copy(), solve(env.site, env.task)
        for cut in range(0, len(plan), 3):
            obs, _ = env.reset(options={"site": start})
            for a in plan[:cut]:
                obs, *_ = env.step(a)
            for _ in range(12):
                assert seen.setdefault(obs.tobytes(), state(env.site)) == state(env.site)
                obs, *_ = env.step(int(rng.integers(11)))
    assert len(seen) > 300


def test_frames_draw_the_carried_slope_and_what_the_car_stands_under():
    env = CraftEnv("SimpleTwoStory", render_mode="rgb_array")
    frames = []
    for site in _carried_and_under_slopes():
        env.reset(options={"site": site})
        frames.append(env.render())
    assert len({f.tobytes() for f in frames}) == 4
    # cell (2, 2) of level 0 is rows 24-47, columns 48-71; its rim shows the slope's bar
    rim = frames[2][24 + 12, 48 + 12 - 12 : 48 + 12 - 8]  # the -x side is plain yellow
    assert (rim == (230, 200, 40)).all()
    assert (frames[2][47 - 1, 48 + 12] == (60, 30, 10)).all()  # the -y side shows the bar


def test_configuration_errors_name_the_bad_value():
    with pytest.raises(ConfigError, match=r"CraftEnv: expected task in .*got 'Tower'"):
        CraftEnv("Tower")
    with pytest.raises(ConfigError, match=r"observation in \['grid', 'image'\], got 'rgb'"):
        CraftEnv(observation="rgb")
    with pytest.raises(ConfigError, match=r"layout in \['random', 'craftenv'\], got 'fixed'"):
        CraftEnv(layout="fixed")
    with pytest.raises(ConfigError, match=r"render_mode in \['rgb_array'\] or None"):
        CraftEnv(render_mode="human")
    with pytest.raises(ConfigError, match=r"options\['site'\] to be a Site of size"):
        CraftEnv().reset(options={"site": "nope"})
    for tile in ("24", 2.5):
        with pytest.raises(ConfigError, match=r"expected an int tile >= 2 pixels"):
            CraftEnv(tile=tile)
    with pytest.raises(SpaceError, match=r"CraftEnv.step: expected an action in \[0, 11\)"):
        env = CraftEnv()
        env.reset(seed=0)
        env.step(11)


def test_a_custom_task_runs():
    tiny = Task(name="Tiny", blocks=((2, 2, 0),), num_blocks=1, size=(3, 3, 2))
    env = CraftEnv(tiny)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (9 * 18 + 12,)
    plan = solve(env.site, tiny)
    assert sum(env.step(a)[1] for a in plan) == best_return(tiny) == 9.0


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        # cases that once passed: outside the site (an IndexError at reset), more loose objects
        # than cells off the blueprint (a NumPy error), too few blocks (never completes)
        ({"blocks": ((5, 0, 0),)},
         r"cells \(x, y, level\) inside the size \(4, 4, 3\) .* got \(5, 0, 0\)"),
        ({"blocks": ((0, 0, 0),), "num_blocks": 20},
         r"fit on the 15 ground cells off the blueprint .* got num_blocks \+ num_slopes = 20"),
        ({"blocks": ((0, 0, 0), (1, 0, 0)), "num_blocks": 1},
         r"num_blocks >= 2, num_slopes >= 0\), got num_blocks=1, num_slopes=0"),
        ({"blocks": ((0, 0, 1),)}, r"rest on a blueprint block, got \(0, 0, 1\) with no block"),
        ({"blocks": ((0, 0, 0),), "slopes": (((1, 1, 0), (3, 1, 0)),), "num_slopes": 1},
         r"foot in a cell next to its body .* got body \(1, 1, 0\) and foot \(3, 1, 0\)"),
        ({"blocks": ((0, 0, 0),), "slopes": (((1, 1, 0), (1, 2, 0)),)},
         r"num_slopes >= 1\), got num_blocks=4, num_slopes=0"),
        ({"blocks": ((0, 0, 0), (0, 0, 0))}, r"one part per blueprint cell, got several"),
        ({"blocks": ()}, r"at least one block or slope, got none"),
        ({"blocks": ((0, 0, 0),), "size": (4, 0, 3)}, r"size=\(width, length, levels\) of ints"),
        ({"blocks": ((0, 0, 0),), "num_blocks": -1}, r"an int num_blocks >= 0, got -1"),
        ({"blocks": ((0, 0, 0),), "fixed_blocks": ((1, 1),)},
         r"fixed layout of num_blocks=4 blocks .* got 1 and 0"),
        ({"blocks": ((0, 0, 0),), "num_blocks": 1, "fixed_blocks": ((4, 1),)},
         r"fixed positions on the 4 x 4 ground, got \(4, 1\)"),
    ],
)  # fmt: skip
def test_a_task_is_checked_when_it_is_made(kwargs, match):
    with pytest.raises(ConfigError, match=r"Task 'Bad': expected .*" + match):
        Task(name="Bad", **kwargs)


def test_craftenv_layout_needs_a_fixed_start_and_task_a_task():
    tiny = Task(name="Tiny", blocks=((2, 2, 0),), num_blocks=1, size=(3, 3, 2))
    with pytest.raises(ConfigError, match=r"layout='craftenv' expects a task with a fixed start"):
        CraftEnv(tiny, layout="craftenv")
    with pytest.raises(ConfigError, match=r"expected task in .* or a Task, got int"):
        CraftEnv(3)


@pytest.mark.slow
def test_true_reward_dqn_learns_a_one_block_site_that_random_play_rarely_builds():
    """8000 DQN steps on a 2 x 3 site with one block: 50 s to 4 minutes on two shared cores."""
    import torch
    from gymnasium.wrappers import TimeLimit

    from agents.discrete_agents import TrueRewardDQN
    from agents.discrete_config import DiscreteAgentConfig, DQNConfig

    torch.set_num_threads(1)
    tiny = Task(name="Tiny", blocks=((1, 2, 0),), num_blocks=1, size=(2, 3, 2))

    def make():
        return TimeLimit(CraftEnv(tiny), max_episode_steps=30)

    def success_rate(policy):
        env, wins = make(), 0
        for i in range(50):
            obs, _ = env.reset(seed=10_000 + i)
            rng, done = np.random.default_rng(i), False
            while not done:
                obs, _, terminated, truncated, _ = env.step(policy(obs, rng))
                done = terminated or truncated
            wins += terminated
        return wins / 50

    random_rate = success_rate(lambda obs, rng: int(rng.integers(11)))
    cfg = DiscreteAgentConfig(
        dqn=DQNConfig(hidden_sizes=(64, 64), batch_size=32, eps_decay_steps=4000, gamma=0.9,
                      double_q=True, n_step=3),
        seed_steps=500,
    )  # fmt: skip
    agent = TrueRewardDQN(make(), cfg, seed=0).learn(8000)
    learned_rate = success_rate(lambda obs, rng: int(agent.predict(obs)))
    assert random_rate <= 0.1
    assert learned_rate >= 0.8


@pytest.mark.parametrize("algo", ["star-discrete", "pebble-discrete", "dqn-true"])
def test_pbrl_gym_train_runs_the_discrete_agents_with_the_craft_defaults(algo, tmp_path, capsys):
    import json

    from pbrl_gym.cli import main

    out = tmp_path / algo
    labels = [] if algo == "dqn-true" else ["--segment-length", "10", "--max-feedback", "20",
                                            "--reward-updates", "5"]  # fmt: skip
    rc = main(["train", "--env", "pbrl/Craft-StripShaped-v0", "--algo", algo, "--steps", "150",
               "--out", str(out), "--batch", "16", "--eval-episodes", "1", *labels,
               "--no-progress", "--no-rerun"])  # fmt: skip
    assert rc == 0
    assert "pbrl/Craft-StripShaped-v0 defaults applied" in capsys.readouterr().err
    meta = json.loads((out / "config.json").read_text())
    dqn = meta["agent_config"]["dqn"]
    assert (dqn["gamma"], dqn["double_q"], dqn["n_step"], dqn["hidden_sizes"]) == (
        0.95, True, 3, [256, 256],
    )  # fmt: skip
    assert dqn["batch_size"] == 16  # the explicit flag wins over the preset's 64
    assert (out / "eval.json").exists()
