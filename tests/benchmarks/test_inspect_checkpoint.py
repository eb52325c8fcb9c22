"""The figures of ``benchmarks/inspect_checkpoint.py``: ``--episodes`` and ``--regularizer``."""

import math
from dataclasses import replace

import gymnasium as gym
import numpy as np
import pytest

from agents.pebble import PEBBLE
from agents.star import STAR
from benchmarks.inspect_checkpoint import (
    _pair_accuracy,
    _rank_corr,
    agent_regularizer_alignment,
)
from pbrl_gym import PreferenceEnv, ScriptedTeacher


def test_rank_corr_is_one_for_a_monotone_map_and_minus_one_reversed():
    true = np.array([3.0, 1.0, 7.0, 2.0])
    assert _rank_corr(true, np.exp(true)) == 1.0
    assert _rank_corr(true, -true) == -1.0


def test_pair_accuracy_counts_only_pairs_wider_than_the_gap():
    true = np.array([0.0, 10.0, 50.0, 55.0])
    # The learned returns swap the close pair (50 vs 55) and the 0 vs 10 pair: both are within
    # a gap of 20, so they do not count; every wider pair is ordered right.
    learned = np.array([1.0, 0.0, 9.0, 8.0])
    assert _pair_accuracy(true, learned, min_gap=20.0) == 1.0
    # With no gap every ordered pair counts: 4 of 6 are right.
    assert math.isclose(_pair_accuracy(true, learned, min_gap=0.0), 4 / 6)


def test_pair_accuracy_is_nan_without_a_wide_pair():
    assert math.isnan(_pair_accuracy(np.array([1.0, 2.0]), np.array([2.0, 1.0]), min_gap=5.0))


def _tiny_agent(algo_cls, **cfg_changes):
    env = PreferenceEnv(gym.make("Pendulum-v1"), segment_length=10, teacher=ScriptedTeacher(),
                        max_feedback=10, reward_updates=3, seed=0)  # fmt: skip
    cfg = algo_cls.default_config().scaled((32,), 32, seed_steps=50, pretrain_steps=50,
                                           feedback_every=100, **cfg_changes)  # fmt: skip
    return algo_cls(env, cfg, seed=0).learn(300)


def test_regularizer_alignment_scales_with_eta_and_bounds_the_cosines():
    agent = _tiny_agent(STAR)
    base = agent_regularizer_alignment(agent, states=256)
    assert base["eta"] == 0.1
    assert -1.0 <= base["action_cos"] <= 1.0 and -1.0 <= base["param_cos"] <= 1.0
    assert 0.0 <= base["action_same_way"] <= 1.0
    # The regulariser's parameter gradient is linear in eta; the critic's does not depend on it.
    agent.conservative.cfg = replace(agent.conservative.cfg, eta=1.0)
    tenfold = agent_regularizer_alignment(agent, states=256)
    assert math.isclose(tenfold["param_norm_ratio_reg_actor"],
                        10 * base["param_norm_ratio_reg_actor"], rel_tol=1e-4)  # fmt: skip
    assert math.isclose(tenfold["action_cos"], base["action_cos"], rel_tol=1e-6)


def test_regularizer_alignment_refuses_an_agent_without_pr():
    with pytest.raises(ValueError, match="expects STAR on TD3 with PR on; got backbone 'sac'"):
        agent_regularizer_alignment(_tiny_agent(PEBBLE), states=16)
