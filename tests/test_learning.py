from __future__ import annotations

import gymnasium as gym

from pbrl_gym import PreferenceEnv, ScriptedTeacher
from pbrl_gym.evaluation import collect_rollouts, reward_agreement


def test_200_scripted_labels_learn_a_reward_that_matches_the_true_one_on_held_out_data():
    env = PreferenceEnv(
        gym.make("Hopper-v5"),
        segment_length=25,
        teacher=ScriptedTeacher(seed=0),
        max_feedback=200,
        seed=0,
    )
    collect_rollouts(env, episodes=10, seed=0)
    for _ in range(4):  # rounds of disagreement-sampled queries as data accumulates
        collect_rollouts(env, episodes=5, seed=100 + env.num_feedback)
        env.request_feedback(50)
    assert env.num_feedback == 200
    held_out = collect_rollouts(gym.make("Hopper-v5"), episodes=8, seed=10_000)
    fig = reward_agreement(env.reward_model, held_out, segment_length=10, pairs=2000, seed=0)
    # An untrained model scores about 0 and a sign-flipped loss a negative correlation.
    assert fig["pearson"] > 0.6, fig
    assert fig["preference_accuracy"] > 0.8, fig
