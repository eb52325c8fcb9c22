from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import pbrl_gym.envs
from pbrl_gym.envs import SOKOBAN_IDS, register_envs
from pbrl_gym.envs.sokoban import Room, SokobanEnv, generate_room, solve
from pbrl_gym.errors import ConfigError, SpaceError


def _room(rows: list[str]) -> Room:
    """Parse '#' wall, '.' target, '$' box, '*' box on target, '@' player, '+' player on target."""
    walls, targets, boxes, player = set(), set(), set(), None
    for r, line in enumerate(rows):
        for c, ch in enumerate(line):
            if ch == "#":
                walls.add((r, c))
            if ch in ".*+":
                targets.add((r, c))
            if ch in "$*":
                boxes.add((r, c))
            if ch in "@+":
                player = (r, c)
    return Room(
        len(rows), len(rows[0]), frozenset(walls), frozenset(targets), frozenset(boxes), player
    )


LINE = _room(["#####", "#@$.#", "#   #", "#   #", "#####"])


def test_all_ids_registered_with_time_limit():
    assert pbrl_gym.envs.SOKOBAN_IDS == SOKOBAN_IDS
    for env_id in SOKOBAN_IDS:
        env = gym.make(env_id)
        assert env.spec.max_episode_steps == 120
        size = int(env_id.split("-")[2][0])
        assert env.observation_space.shape == (size, size, 3)
        assert env.action_space == gym.spaces.Discrete(8)
        assert env.unwrapped.num_boxes == int(env_id.split("-")[3])
    register_envs()  # a second registration is a no-op, not an error


@pytest.mark.parametrize("env_id", SOKOBAN_IDS)
def test_check_env_passes(env_id):
    check_env(gym.make(env_id, render_mode="rgb_array").unwrapped, skip_render_check=False)


def test_observation_is_normalised_image_in_space():
    env = gym.make("pbrl/Sokoban-Push-6x6-2-v0")
    obs, _ = env.reset(seed=1)
    assert obs.dtype == np.float32 and obs.shape == (6, 6, 3)
    assert env.observation_space.contains(obs)
    assert obs.min() >= 0.0 and obs.max() <= 1.0
    # one pixel per cell: the border is wall (black)
    assert np.all(obs[0] == 0.0) and np.all(obs[:, -1] == 0.0)


def test_one_hot_observation_holds_the_same_map_one_channel_per_cell_content():
    from pbrl_gym.envs.sokoban.render import OBS_COLORS

    rgb = gym.make("pbrl/Sokoban-Push-6x6-2-v0")
    hot = gym.make("pbrl/Sokoban-Push-6x6-2-v0", observation="one_hot")
    assert hot.observation_space.shape == (6, 6, 7)
    check_env(hot.unwrapped)
    a, _ = rgb.reset(seed=3)
    b, _ = hot.reset(seed=3)
    for action in [4, 6, 1, 7, 2, 5, 0, 3] * 4:
        assert hot.observation_space.contains(b)
        assert np.all(b.sum(-1) == 1.0)
        np.testing.assert_array_equal(OBS_COLORS[b.argmax(-1)], a)  # same cells
        a, ra, *_ = rgb.step(action)
        b, rb, *_ = hot.step(action)
        assert ra == rb
    with pytest.raises(ConfigError, match=r"observation in \['one_hot', 'rgb'\], got 'gray'"):
        SokobanEnv(observation="gray")


def test_same_seed_same_room_and_fresh_rooms_without_seed():
    env = gym.make("pbrl/Sokoban-Push-7x7-2-v0")
    a, _ = env.reset(seed=42)
    b, _ = env.reset(seed=42)
    np.testing.assert_array_equal(a, b)
    rooms = {env.reset()[0].tobytes() for _ in range(20)}
    assert len(rooms) >= 15
    seeded = {env.reset(seed=s)[0].tobytes() for s in range(20)}
    assert len(seeded) >= 15


@pytest.mark.parametrize("env_id", SOKOBAN_IDS)
def test_generated_rooms_are_solvable_and_plan_return_matches_reward_table(env_id):
    env = gym.make(env_id)
    lengths = []
    for seed in range(40):
        _, info = env.reset(seed=seed)
        assert info["success"] == 0.0 and not info["is_success"]
        start_on = info["boxes_on_target"]
        plan = solve(env.unwrapped.room)
        assert plan, f"seed {seed} of {env_id} is not solvable"
        total, terminated = 0.0, False
        for action in plan:
            _, reward, terminated, truncated, info = env.step(action)
            total += reward
        assert terminated and info["success"] == 1.0 and info["is_success"] and not truncated
        boxes = env.unwrapped.num_boxes
        assert total == pytest.approx(-0.1 * len(plan) + (boxes - start_on) + 10.0)
        lengths.append(len(plan))
    assert np.mean(lengths) > 2.0  # rooms are not all one push away


def test_push_onto_target_terminates_with_bonus():
    env = SokobanEnv(dim_room=(5, 5), num_boxes=1)
    env.reset(seed=0, options={"room": LINE})
    obs, reward, terminated, truncated, info = env.step(5)  # push-right
    assert reward == pytest.approx(-0.1 + 1.0 + 10.0)
    assert terminated and not truncated and info["is_success"]
    assert env.room.player == (1, 2) and env.room.boxes == {(1, 3)}


def test_move_action_does_not_push_and_walls_block():
    env = SokobanEnv(dim_room=(5, 5), num_boxes=1)
    obs0, _ = env.reset(options={"room": LINE})
    obs, reward, terminated, _, _ = env.step(1)  # move right into the box: blocked
    np.testing.assert_array_equal(obs, obs0)
    assert reward == pytest.approx(-0.1) and not terminated
    obs, reward, _, _, _ = env.step(4)  # push-left into the wall: blocked
    np.testing.assert_array_equal(obs, obs0)
    obs, _, _, _, _ = env.step(3)  # move down onto free floor
    assert env.room.player == (2, 1)


def test_push_off_target_costs_one():
    room = _room(["######", "#@*  #", "#    #", "#    #", "######"])
    env = SokobanEnv(dim_room=(5, 6), num_boxes=1)
    env.reset(options={"room": room})
    # the room starts solved; pushing the box off its target is penalised
    _, reward, terminated, _, info = env.step(5)
    assert reward == pytest.approx(-0.1 - 1.0)
    assert not terminated and info["boxes_on_target"] == 0


def test_truncates_after_120_steps():
    env = gym.make("pbrl/Sokoban-Push-5x5-1-v0")
    env.reset(seed=0, options={"room": _room(["#####", "#@  #", "#   #", "#$ .#", "#####"])})
    for t in range(120):
        _, _, terminated, truncated, _ = env.step(2)  # bump into the top wall
        assert not terminated
        assert truncated == (t == 119)


def test_render_rgb_array_and_no_mode():
    env = gym.make("pbrl/Sokoban-Push-7x7-1-v0", render_mode="rgb_array")
    env.reset(seed=3)
    frame = env.render()
    assert frame.shape == (112, 112, 3) and frame.dtype == np.uint8
    assert len(np.unique(frame.reshape(-1, 3), axis=0)) > 4
    plain = SokobanEnv()
    plain.reset(seed=0)
    with pytest.warns(UserWarning, match="render_mode"):
        assert plain.render() is None


def test_errors_say_what_was_expected():
    with pytest.raises(ConfigError, match=r"dim_room=\(height, width\) with both >= 4"):
        SokobanEnv(dim_room=(3, 3))
    with pytest.raises(ConfigError, match="num_boxes >= 1"):
        SokobanEnv(num_boxes=0)
    with pytest.raises(ConfigError, match="render_mode"):
        SokobanEnv(render_mode="human")
    env = SokobanEnv(dim_room=(6, 6))
    with pytest.raises(ConfigError, match=r"Room of size \(6, 6\)"):
        env.reset(options={"room": LINE})
    env.reset(seed=0)
    with pytest.raises(SpaceError, match=r"action in \[0, 8\)"):  # also a ValueError
        env.step(8)
    for bad in ({"dim_room": 5}, {"dim_room": (6.0, 6)}, {"num_boxes": "2"}, {"num_boxes": 1.5}):
        with pytest.raises(ConfigError, match="SokobanEnv: expected"):
            SokobanEnv(**bad)
    with pytest.raises(ConfigError, match="no solvable"):
        generate_room(4, 4, 3, np.random.default_rng(0), max_tries=5)


def test_a_given_room_is_checked_before_it_is_played():
    expect = r"SokobanEnv.reset: expected options\['room'\] to be a room with "
    two = SokobanEnv(dim_room=(5, 5), num_boxes=2)
    with pytest.raises(ConfigError, match=expect + r"num_boxes=2 boxes .* got 1 boxes and 1 "):
        two.reset(options={"room": LINE})  # it would terminate with success 0.0
    env = SokobanEnv(dim_room=(5, 5))
    no_border = _room(["@$.  ", "#   #", "#   #", "#   #", "#####"])
    # it would walk the player off the grid through negative indices
    with pytest.raises(ConfigError, match=expect + r"a wall border, got no wall at \[\(0, 0\)"):
        env.reset(options={"room": no_border})
    two_targets = _room(["#####", "#@$.#", "#  .#", "#   #", "#####"])
    with pytest.raises(ConfigError, match=expect + r"num_boxes=1 boxes .* 1 boxes and 2 targets"):
        env.reset(options={"room": two_targets})
    for field, value, name in (
        ("player", (1, 0), "player"),  # in the wall border
        ("player", (9, 9), "player"),  # off the grid
        ("boxes", frozenset({(2, 0)}), "box"),
    ):
        room = dataclasses.replace(LINE, **{field: value})
        with pytest.raises(ConfigError, match=expect + rf"every {name} on a floor cell .* got a"):
            env.reset(options={"room": room})
    inner_wall = dataclasses.replace(LINE, walls=LINE.walls | {(2, 2)}, player=(2, 2))
    with pytest.raises(ConfigError, match=r"every player on a floor cell .* at \(2, 2\)"):
        env.reset(options={"room": inner_wall})
    with pytest.raises(ConfigError, match=r"player is not on a box, got both at \(1, 2\)"):
        env.reset(options={"room": dataclasses.replace(LINE, player=(1, 2))})
    obs, _ = env.reset(options={"room": LINE})  # a valid room still plays
    assert env.step(5)[2]


def test_generator_is_a_function_of_the_rng_state():
    a = generate_room(7, 7, 2, np.random.default_rng(7))
    b = generate_room(7, 7, 2, np.random.default_rng(7))
    assert a == b and not a.solved
    assert a.player not in a.walls and not (a.boxes & a.walls)


def _trajectory_reward(model, env_id, seed, actions):
    env = gym.make(env_id)
    obs, _ = env.reset(seed=seed)
    observations, terminated = [], False
    for a in actions:
        observations.append(obs)
        obs, _, terminated, _, _ = env.step(a)
    return model.predict(np.stack(observations), np.asarray(actions)), terminated


@pytest.fixture
def one_torch_thread():
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def test_learned_reward_does_not_teach_avoiding_the_solution(one_torch_thread):
    """Sokoban ends when solved: with PreferenceEnv's absorbing state, solving must pay."""
    import pbrl_gym

    env_id = "pbrl/Sokoban-Push-5x5-1-v0"
    env = pbrl_gym.PreferenceEnv(
        gym.make(env_id), segment_length=10, teacher=pbrl_gym.ScriptedTeacher(seed=0),
        sampler="uniform", queries_per_feedback=150, max_feedback=300, reward_updates=30, seed=0,
    )  # fmt: skip
    rng = np.random.default_rng(0)
    for ep in range(300):  # random play, half the episodes finished by the solver
        env.reset(seed=ep)
        for _ in range(int(rng.integers(0, 8))):
            _, _, terminated, truncated, _ = env.step(int(rng.integers(0, 4)))  # moves only
        plan = (
            solve(env.unwrapped.room) if ep % 2 == 0 else [int(a) for a in rng.integers(0, 8, 20)]
        )
        for a in plan:
            _, _, terminated, truncated, _ = env.step(a)
            if terminated or truncated:
                break
    env.request_feedback()
    env.request_feedback()
    assert env.num_feedback == 300
    model = env.reward_model
    horizon = env.segment_length
    beats_same_length, beats_wandering = 0, 0
    rooms = range(1000, 1030)
    for seed in rooms:
        probe = gym.make(env_id)
        probe.reset(seed=seed)
        plan = solve(probe.unwrapped.room)
        assert len(plan) <= horizon
        r_solve, solved = _trajectory_reward(model, env_id, seed, plan)
        assert solved
        # walking around without pushing never solves
        walk = [int(a) for a in np.random.default_rng(seed).integers(0, 4, 120)]
        r_walk, solved = _trajectory_reward(model, env_id, seed, walk)
        assert not solved
        # after termination the agent gets the absorbing state's reward, exactly 0
        beats_same_length += r_solve.sum() > r_walk[:horizon].sum()
        beats_wandering += r_solve.sum() > r_walk.sum()
    assert beats_same_length >= 27
    assert beats_wandering >= 27
