from __future__ import annotations

import numpy as np
import pytest

from agents.graph_q import GraphQConfig, TransitionGraph
from pbrl_gym.errors import ConfigError

GAMMA = 0.9


def _random_mdp(num_states: int, num_actions: int, seed: int, stochastic: bool):
    """A random MDP with negative rewards and an absorbing terminal state ``num_states``.

    Returns:
        ``P (S, A, S+1)`` transition probabilities and ``R (S, A)`` rewards.
    """
    rng = np.random.default_rng(seed)
    P = np.zeros((num_states, num_actions, num_states + 1))
    for s in range(num_states):
        for a in range(num_actions):
            if stochastic:
                succ = rng.choice(num_states + 1, size=2, replace=False)
                P[s, a, succ] = rng.dirichlet([1.0, 1.0])
            else:
                P[s, a, rng.integers(num_states + 1)] = 1.0
    R = rng.uniform(-1.0, 0.0, size=(num_states, num_actions))
    return P, R


def _q_star(P, R, allowed=None, tol=1e-12):
    """Bellman optimality (allowed=None) or in-sample variant over an ``allowed (S, A)`` mask."""
    S, A = R.shape
    Q = np.zeros((S, A))
    for _ in range(100_000):
        Qm = Q if allowed is None else np.where(allowed, Q, -np.inf)
        V = np.append(Qm.max(axis=1), 0.0)  # terminal value 0
        new = R + GAMMA * P @ V
        if np.abs(new - Q).max() < tol:
            return new
        Q = new
    raise AssertionError("value iteration did not converge")


def _fill(graph, P, R, pairs, rng, repeats=1):
    S = R.shape[0]
    for _ in range(repeats):
        for s, a in pairs:
            nxt = rng.choice(S + 1, p=P[s, a])
            graph.add(np.int64(s), a, R[s, a], np.int64(nxt), terminated=bool(nxt == S))


def _qhat(graph, S, A):
    Q, M = np.zeros((S, A)), np.zeros((S, A), bool)
    for s in range(S):
        found = graph.lookup(np.int64(s))
        if found is not None:
            Q[s], M[s] = found
    return Q, M


def _graph(A=3, capacity=100_000):
    return TransitionGraph((), np.int64, A, GraphQConfig(capacity=capacity, gamma=GAMMA))


def test_full_coverage_equals_q_star_deterministic():
    P, R = _random_mdp(8, 3, seed=0, stochastic=False)
    g = _graph()
    pairs = [(s, a) for s in range(8) for a in range(3)]
    _fill(g, P, R, pairs, np.random.default_rng(0))
    info = g.value_iteration()
    assert info["graph/max_change"] <= 1e-10  # converged
    Q, M = _qhat(g, 8, 3)
    assert M.all()
    np.testing.assert_allclose(Q, _q_star(P, R), atol=1e-8)


@pytest.mark.parametrize("seed", range(5))
def test_partial_coverage_lower_bounds_q_star(seed):
    S, A = 8, 3
    P, R = _random_mdp(S, A, seed=seed, stochastic=False)
    rng = np.random.default_rng(seed)
    # behaviour policy: one to two actions per state, every state acted in (Theorem 4.1 setting)
    allowed = np.zeros((S, A), bool)
    for s in range(S):
        allowed[s, rng.choice(A, size=rng.integers(1, 3), replace=False)] = True
    g = _graph(A)
    _fill(g, P, R, list(zip(*np.nonzero(allowed), strict=True)), rng)
    g.value_iteration()
    Q, M = _qhat(g, S, A)
    np.testing.assert_array_equal(M, allowed)
    q_star = _q_star(P, R)
    assert np.all(Q[M] <= q_star[M] + 1e-7)
    # it is the in-sample fixed point (strictly below Q*: the test after this one)
    np.testing.assert_allclose(Q[M], _q_star(P, R, allowed)[M], atol=1e-8)


def test_lower_bound_is_strict_when_best_action_unseen():
    # chain 0 -> 1 -> terminal; in state 1 action 0 costs -1, action 1 costs -0.1 but is unseen
    P = np.zeros((2, 2, 3))
    P[0, :, 1] = 1.0
    P[1, :, 2] = 1.0
    R = np.array([[-0.5, -0.5], [-1.0, -0.1]])
    g = _graph(2)
    _fill(g, P, R, [(0, 0), (1, 0)], np.random.default_rng(0))
    g.value_iteration()
    Q, _ = _qhat(g, 2, 2)
    assert Q[0, 0] == pytest.approx(-0.5 + GAMMA * -1.0)
    assert Q[0, 0] < _q_star(P, R)[0, 0]  # max over dA(s'), not over all actions


def test_stochastic_counts_give_empirical_fixed_point_and_approach_q_star():
    S, A = 6, 2
    P, R = _random_mdp(S, A, seed=3, stochastic=True)
    g = _graph(A)
    rng = np.random.default_rng(3)
    pairs = [(s, a) for s in range(S) for a in range(A)]
    _fill(g, P, R, pairs, rng, repeats=400)
    g.value_iteration()
    Q, _ = _qhat(g, S, A)
    # empirical transition probabilities rebuilt from the same samples
    rng = np.random.default_rng(3)
    counts = np.zeros_like(P)
    for _ in range(400):
        for s, a in pairs:
            counts[s, a, rng.choice(S + 1, p=P[s, a])] += 1
    P_hat = counts / counts.sum(axis=2, keepdims=True)
    np.testing.assert_allclose(Q, _q_star(P_hat, R), atol=1e-8)
    assert np.abs(Q - _q_star(P, R)).max() < 0.25


def test_sampled_backward_updates_converge_to_same_fixed_point():
    S, A = 8, 3
    P, R = _random_mdp(S, A, seed=1, stochastic=False)
    g_full, g_batch = _graph(A), _graph(A)
    pairs = [(s, a) for s in range(S) for a in range(A)]
    _fill(g_full, P, R, pairs, np.random.default_rng(1))
    _fill(g_batch, P, R, pairs, np.random.default_rng(1))
    g_full.value_iteration()
    for _ in range(2000):
        g_batch.update(batch_size=4)
    np.testing.assert_allclose(_qhat(g_batch, S, A)[0], _qhat(g_full, S, A)[0], atol=1e-6)


def test_terminal_transitions_do_not_bootstrap_and_truncated_ones_do():
    g = TransitionGraph((), np.int64, 1, GraphQConfig(gamma=0.5))
    g.add(np.int64(0), 0, 1.0, np.int64(1), terminated=True)
    g.add(np.int64(1), 0, 4.0, np.int64(1), terminated=False)  # self loop: Q = 4 / (1 - 0.5)
    g.add(np.int64(2), 0, 1.0, np.int64(1), terminated=False)  # truncated: bootstraps from 1
    g.value_iteration(tol=1e-12)
    assert g.lookup(np.int64(0))[0][0] == pytest.approx(1.0)
    assert g.lookup(np.int64(1))[0][0] == pytest.approx(8.0)
    assert g.lookup(np.int64(2))[0][0] == pytest.approx(1.0 + 0.5 * 8.0)


def test_vertices_are_hashed_by_observation_and_edges_counted():
    g = TransitionGraph((2, 2), np.float32, 4)
    a, b = np.zeros((2, 2), np.float32), np.eye(2, dtype=np.float32)
    g.add(a, 1, 0.0, b, terminated=False)
    g.add(a.copy(), 1, 0.0, b.copy(), terminated=False)
    g.add(a, 2, 0.0, a, terminated=False)
    assert g.num_vertices == 2 and g.num_edges == 2 and len(g) == 3
    q, mask = g.lookup(a)
    assert mask.tolist() == [False, True, True, False]
    assert g.lookup(np.ones((2, 2), np.float32)) is None
    # a new action starts at Q-hat = 0 (Appendix A.2)
    np.testing.assert_array_equal(q, np.zeros(4))


def test_capacity_evicts_oldest_and_frees_vertices():
    g = TransitionGraph((), np.int64, 2, GraphQConfig(capacity=3, gamma=0.5))
    g.add(np.int64(0), 0, 1.0, np.int64(1), terminated=False)
    g.add(np.int64(1), 1, 1.0, np.int64(2), terminated=False)
    g.add(np.int64(1), 1, 1.0, np.int64(2), terminated=False)
    assert g.num_edges == 2 and g.num_vertices == 3
    g.add(np.int64(5), 0, 1.0, np.int64(6), terminated=False)  # evicts 0 -a0-> 1
    assert len(g) == 3
    assert g.lookup(np.int64(0)) is None
    assert g.lookup(np.int64(1))[1].tolist() == [False, True]
    g.add(np.int64(7), 0, 1.0, np.int64(8), terminated=False)  # evicts one copy of 1 -a1-> 2
    assert g.lookup(np.int64(1))[1].tolist() == [False, True]  # N went 2 -> 1, edge kept
    g.add(np.int64(9), 0, 1.0, np.int64(9), terminated=False)  # evicts the last copy
    assert g.lookup(np.int64(1)) is None and g.lookup(np.int64(2)) is None
    assert g.num_vertices == 5  # 5, 6, 7, 8, 9
    batch = g.sample(16, np.random.default_rng(0))
    assert set(batch["obs"].tolist()) <= {5, 7, 9}


def test_relabel_rewrites_every_pair_and_sample_reads_it():
    g = TransitionGraph((3,), np.float32, 2)
    rng = np.random.default_rng(0)
    for _ in range(200):
        g.add(
            rng.integers(0, 3, 3).astype(np.float32),
            int(rng.integers(2)),
            0.0,
            rng.integers(0, 3, 3).astype(np.float32),
            terminated=False,
        )
    info = g.relabel(lambda obs, act: obs.sum(axis=1) + 10.0 * act, chunk=7)
    assert info["graph/relabel_pairs"] == g.mask.sum()
    batch = g.sample(64, rng)
    np.testing.assert_allclose(batch["reward"], batch["obs"].sum(1) + 10.0 * batch["act"])
    assert batch["qhat"].shape == (64, 2) and batch["mask"][np.arange(64), batch["act"]].all()
    with pytest.raises(ConfigError, match="expected one per pair"):
        g.relabel(lambda obs, act: np.zeros(1))


def test_state_dict_round_trip():
    P, R = _random_mdp(6, 2, seed=5, stochastic=True)
    g = TransitionGraph((), np.int64, 2, GraphQConfig(capacity=50, gamma=GAMMA))
    _fill(g, P, R, [(s, a) for s in range(6) for a in range(2)], np.random.default_rng(0), 7)
    g.value_iteration()
    h = TransitionGraph((), np.int64, 2, GraphQConfig(capacity=50, gamma=GAMMA))
    h.load_state_dict(g.state_dict())
    assert h.num_edges == g.num_edges and h.num_vertices == g.num_vertices
    for s in range(6):
        a, b = g.lookup(np.int64(s)), h.lookup(np.int64(s))
        assert (a is None) == (b is None)
        if a is not None:
            np.testing.assert_array_equal(a[0], b[0])
            np.testing.assert_array_equal(a[1], b[1])
    _fill(h, P, R, [(0, 0)] * 60, np.random.default_rng(1))  # keeps evicting correctly
    assert len(h) == 50
    with pytest.raises(ConfigError, match="capacity"):
        TransitionGraph((), np.int64, 2, GraphQConfig(capacity=10)).load_state_dict(g.state_dict())


def test_config_and_input_errors():
    with pytest.raises(ConfigError, match="0 <= gamma < 1"):
        GraphQConfig(gamma=1.0)
    with pytest.raises(ConfigError, match="capacity >= 1"):
        GraphQConfig(capacity=0)
    g = TransitionGraph((2,), np.float32, 3)
    with pytest.raises(ConfigError, match=r"action in \[0, 3\)"):
        g.add(np.zeros(2), 3, 0.0, np.zeros(2), terminated=False)
    with pytest.raises(ConfigError, match=r"shape \(2,\), got \(3,\)"):
        g.add(np.zeros(3), 0, 0.0, np.zeros(3), terminated=False)
    with pytest.raises(ConfigError, match="empty"):
        g.sample(4, np.random.default_rng(0))


def test_transitions_keep_their_own_reward_until_relabelled():
    g = TransitionGraph((), np.int64, 1)
    g.add(np.int64(0), 0, 1.0, np.int64(1), terminated=False)
    g.add(np.int64(0), 0, 3.0, np.int64(2), terminated=False)  # same pair, another reward
    batch = g.sample(64, np.random.default_rng(0))
    assert set(batch["reward"].tolist()) == {1.0, 3.0}
    g.value_iteration()  # Eq. (11) uses r-hat(s, a), the newest label of the pair
    assert g.lookup(np.int64(0))[0][0] == pytest.approx(3.0)
    g.relabel(lambda obs, act: np.full(len(obs), 5.0))
    assert set(g.sample(16, np.random.default_rng(1))["reward"].tolist()) == {5.0}


class _AllIndices:
    """Stands in for a Generator: ``integers(0, n, size)`` returns every ring index once."""

    def integers(self, low, high, size):
        return np.arange(high)


def test_multi_step_sample_follows_episodes_and_stops_at_their_ends():
    g = TransitionGraph((), np.int64, 1, GraphQConfig(capacity=5, gamma=0.5))
    steps = [  # (s, r, s', terminated, truncated); the first is evicted by the sixth
        (0, 1.0, 1, False, False),
        (1, 2.0, 2, True, False),  # terminal
        (10, 4.0, 11, False, True),  # truncated
        (20, 8.0, 21, False, False),
        (21, 16.0, 22, False, False),
        (22, 32.0, 23, False, False),  # newest: the episode is not finished
    ]
    for s, r, d, term, trunc in steps:
        g.add(np.int64(s), 0, r, np.int64(d), terminated=term, truncated=trunc)
    b = g.sample(5, _AllIndices(), n_step=3)
    by_obs = {int(o): i for i, o in enumerate(b["obs"])}
    expect = {  # obs: (k-step return, s_{t+k}, terminated, gamma^k)
        1: (2.0, 2, True, 0.5),
        10: (4.0, 11, False, 0.5),
        20: (8.0 + 0.5 * 16.0 + 0.25 * 32.0, 23, False, 0.125),
        21: (16.0 + 0.5 * 32.0, 23, False, 0.25),
        22: (32.0, 23, False, 0.5),
    }
    assert set(by_obs) == set(expect)
    for obs, (ret, nxt, term, disc) in expect.items():
        i = by_obs[obs]
        assert b["reward"][i] == pytest.approx(ret)
        assert (int(b["next_obs"][i]), bool(b["terminated"][i])) == (nxt, term)
        assert b["discount"][i] == pytest.approx(disc)
    one = g.sample(5, _AllIndices())
    np.testing.assert_array_equal(one["reward"], g.transition_reward[:5])
    np.testing.assert_allclose(one["discount"], 0.5)
    with pytest.raises(ConfigError, match="n_step >= 1, got 0"):
        g.sample(2, np.random.default_rng(0), n_step=0)


def test_episode_ends_survive_checkpoints():
    g = TransitionGraph((), np.int64, 1, GraphQConfig(capacity=8))
    g.add(np.int64(0), 0, 1.0, np.int64(1), terminated=False)
    g.add(np.int64(1), 0, 1.0, np.int64(2), terminated=False, truncated=True)
    g.add(np.int64(5), 0, 1.0, np.int64(6), terminated=False)
    g.add(np.int64(6), 0, 1.0, np.int64(7), terminated=True)
    g.add(np.int64(9), 0, 1.0, np.int64(3), terminated=False)
    state = g.state_dict()
    h = TransitionGraph((), np.int64, 1, GraphQConfig(capacity=8))
    h.load_state_dict(state)
    np.testing.assert_array_equal(h.episode_end[:5], [False, True, False, True, False])
    b1 = h.sample(5, _AllIndices(), n_step=4)
    b2 = g.sample(5, _AllIndices(), n_step=4)
    for key in ("reward", "next_obs", "discount"):
        np.testing.assert_array_equal(b1[key], b2[key])


def test_scale_rewards_scales_r_hat_and_q_hat_and_keeps_greedy_actions():
    g = _graph()
    for s, a, r, s2, term in [(0, 0, 1.0, 1, False), (1, 1, -0.5, 2, True), (0, 1, 0.25, 2, True)]:
        g.add(np.int64(s), a, r, np.int64(s2), terminated=term)
    g.value_iteration()
    q0, mask = g.lookup(np.int64(0))
    g.scale_rewards(4.0)
    q1, _ = g.lookup(np.int64(0))
    np.testing.assert_allclose(q1, 4.0 * q0)
    assert np.argmax(np.where(mask, q1, -np.inf)) == np.argmax(np.where(mask, q0, -np.inf))
    np.testing.assert_allclose(g.transition_reward[:3], [4.0, -2.0, 1.0])
    assert g.value_iteration()["graph/max_change"] < 1e-9  # still the fixed point of Eq. (11)
    np.testing.assert_allclose(g.lookup(np.int64(0))[0], q1)
    with pytest.raises(ConfigError, match="factor > 0"):
        g.scale_rewards(0.0)


def _pi_hat(q, mask):
    z = np.where(mask, q, -np.inf)
    e = np.exp(z - z.max())
    return e / e.sum()


@pytest.mark.parametrize("bump_reward", [-1.0, -0.5])
def test_a_time_out_state_is_valued_pessimistically_not_at_zero(bump_reward):
    # a wall bump (self loop) and a step into a state where the episode
    # was truncated, so no action was ever recorded there
    g = TransitionGraph((), np.int64, 2, GraphQConfig(gamma=0.95))
    for _ in range(5):
        g.add(np.int64(0), 1, bump_reward, np.int64(0), terminated=False)
    g.add(np.int64(0), 0, -1.0, np.int64(1), terminated=False, truncated=True)
    g.value_iteration(tol=1e-12)
    q, mask = g.lookup(np.int64(0))
    floor = -1.0 / (1 - 0.95)  # the smallest stored reward, forever
    assert g.floor_value == pytest.approx(floor)
    assert q[0] == pytest.approx(-1.0 + 0.95 * floor)
    assert q[1] == pytest.approx(bump_reward / (1 - 0.95))
    # every reward is >= -1, so Q*(s0, 0) <= -1 - 0.95 * 1 is not exceeded
    assert q[0] <= -1.0 - 0.95
    pi = _pi_hat(q, mask)
    assert pi[0] <= 0.5 + 1e-9  # pi-hat no longer favours walking into the time-out state
    if bump_reward > -1.0:
        assert pi[1] > 0.99


def test_a_truncated_successor_is_not_absorbing():
    g = TransitionGraph((), np.int64, 2, GraphQConfig(gamma=0.5))
    g.add(np.int64(0), 0, -1.0, np.int64(1), terminated=False, truncated=True)
    g.add(np.int64(0), 1, -1.0, np.int64(1), terminated=True)
    g.value_iteration(tol=1e-12)
    q, _ = g.lookup(np.int64(0))
    assert q[1] == pytest.approx(-1.0)  # terminal: nothing after it
    assert q[0] == pytest.approx(-1.0 + 0.5 * g.floor_value)  # unexplored, not ended
    assert q[0] < q[1]
    # a later episode acts in the time-out state: the truncated edge bootstraps from it
    g.add(np.int64(1), 0, 5.0, np.int64(2), terminated=True)
    g.value_iteration(tol=1e-12)
    assert g.lookup(np.int64(0))[0][0] == pytest.approx(-1.0 + 0.5 * 5.0)


def test_the_floor_is_zero_when_no_reward_is_negative():
    g = TransitionGraph((), np.int64, 1, GraphQConfig(gamma=0.9))
    g.add(np.int64(0), 0, 1.0, np.int64(1), terminated=False, truncated=True)
    assert g.floor_value == 0.0  # V* >= 0 already: the value the paper gives a fresh edge
    g.value_iteration()
    assert g.lookup(np.int64(0))[0][0] == pytest.approx(1.0)
    g.add(np.int64(1), 0, -3.0, np.int64(2), terminated=False, truncated=True)
    assert g.floor_value == pytest.approx(-30.0)


@pytest.mark.parametrize("seed", range(5))
def test_truncated_episodes_keep_q_hat_below_q_star(seed):
    S, A = 10, 3
    P, R = _random_mdp(S, A, seed=seed, stochastic=False)
    R[0, 0] = -1.0  # the smallest reward of the MDP, and it is in the data (the floor's premise)
    rng = np.random.default_rng(seed)
    explored = range(S // 2)  # the agent acts in these states only
    allowed = np.zeros((S, A), bool)
    for s in explored:
        allowed[s, rng.choice(A, size=rng.integers(1, 3), replace=False)] = True
    allowed[0, 0] = True
    g = _graph(A)
    for s in explored:
        for a in np.flatnonzero(allowed[s]):
            nxt = int(np.argmax(P[s, a]))
            # an episode that reaches an unexplored state is cut there by its time limit
            g.add(np.int64(s), int(a), R[s, a], np.int64(nxt), terminated=nxt == S,
                  truncated=nxt not in explored and nxt != S)  # fmt: skip
    g.value_iteration()
    Q, M = _qhat(g, S, A)
    np.testing.assert_array_equal(M, allowed)
    assert np.all(Q[M] <= _q_star(P, R)[M] + 1e-7)


def test_the_floor_follows_relabels_scaling_and_checkpoints():
    g = TransitionGraph((), np.int64, 2, GraphQConfig(capacity=8, gamma=0.5))
    g.add(np.int64(0), 0, -2.0, np.int64(1), terminated=False)
    g.add(np.int64(1), 1, 3.0, np.int64(2), terminated=False)
    assert g.floor_value == pytest.approx(-4.0)
    g.scale_rewards(0.5)
    assert g.floor_value == pytest.approx(-2.0)
    g.relabel(lambda obs, act: np.where(act == 0, -0.5, 1.0))
    assert g.floor_value == pytest.approx(-1.0)
    h = TransitionGraph((), np.int64, 2, GraphQConfig(capacity=8, gamma=0.5))
    h.load_state_dict(g.state_dict())
    assert h.floor_value == g.floor_value
    g.relabel(lambda obs, act: np.ones(len(obs)))
    assert g.floor_value == 0.0


def test_loading_another_observation_shape_or_dtype_is_refused_by_name():
    g = TransitionGraph((2,), np.float32, 2, GraphQConfig(capacity=8))
    g.add(np.zeros(2), 0, 1.0, np.ones(2), terminated=False)
    state = g.state_dict()
    for shape, dtype in (((3,), np.float32), ((2,), np.uint8)):
        h = TransitionGraph(shape, dtype, 2, GraphQConfig(capacity=8))
        with pytest.raises(ConfigError, match=(
            r"checkpoint holds observations of shape \(2,\) and dtype float32 with 2 actions; "
            rf"this graph stores shape \({shape[0]},\) and dtype {np.dtype(dtype)}"
        )):  # fmt: skip
            h.load_state_dict(state)
    with pytest.raises(ConfigError, match="with 2 actions; this graph .* with 3 actions"):
        TransitionGraph((2,), np.float32, 3, GraphQConfig(capacity=8)).load_state_dict(state)
