from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

import pbrl_gym
from agents import registry
from agents.common.networks import QNets
from agents.discrete_agents import (
    PEBBLEDQN,
    STARDQN,
    DiscreteAgentConfig,
    DQNConfig,
    TrueRewardDQN,
)
from agents.discrete_losses import (
    RegularizedTDConfig,
    TDConfig,
    in_sample_kl,
    regularized_td_loss,
    td_loss,
)
from agents.registry import CheckpointError
from pbrl_gym.errors import ConfigError, SpaceError

TINY = DQNConfig(hidden_sizes=(32,), batch_size=32)


@pytest.fixture(autouse=True)
def _one_torch_thread():
    """Tiny networks run fastest on one thread (and do not oversubscribe shared CPUs)."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def _batch(B=4, D=3, A=3, seed=0):
    g = torch.Generator().manual_seed(seed)
    mask = torch.rand(B, A, generator=g) < 0.6
    act = torch.randint(0, A, (B,), generator=g)
    mask[torch.arange(B), act] = True
    return {
        "obs": torch.randn(B, D, generator=g),
        "next_obs": torch.randn(B, D, generator=g),
        "act": act,
        "reward": torch.randn(B, generator=g),
        "terminated": torch.tensor([0.0, 1.0] * (B // 2)),
        "qhat": torch.randn(B, A, generator=g),
        "mask": mask,
    }


def test_td_loss_target_bootstraps_only_non_terminal():
    nets = QNets.build(3, 3, (8,), seed=0)
    batch = _batch()
    loss, info = td_loss(batch, nets, TDConfig(gamma=0.5))
    with torch.no_grad():
        q = nets.q(batch["obs"])[torch.arange(4), batch["act"]]
        v = nets.target(batch["next_obs"]).max(1).values
        y = batch["reward"] + 0.5 * (1 - batch["terminated"]) * v
    assert float(loss.detach()) == pytest.approx(float(((q - y) ** 2).mean()), rel=1e-5)
    assert info["q_mean"] == pytest.approx(float(q.mean()), rel=1e-5)
    loss.backward()
    assert all(p.grad is None for p in nets.target.parameters())
    assert any(p.grad is not None for p in nets.q.parameters())


def test_td_loss_uses_the_batch_discount_of_multi_step_returns():
    nets = QNets.build(3, 3, (8,), seed=0)
    batch = _batch()
    batch["discount"] = torch.tensor([0.5, 0.5, 0.125, 0.25])
    loss, _ = td_loss(batch, nets, TDConfig(gamma=0.5))
    with torch.no_grad():
        q = nets.q(batch["obs"])[torch.arange(4), batch["act"]]
        v = nets.target(batch["next_obs"]).max(1).values
        y = batch["reward"] + batch["discount"] * (1 - batch["terminated"]) * v
    assert float(loss.detach()) == pytest.approx(float(((q - y) ** 2).mean()), rel=1e-5)
    one_step, _ = td_loss({**batch, "discount": torch.full((4,), 0.5)}, nets, TDConfig(0.5))
    plain, _ = td_loss({k: v for k, v in batch.items() if k != "discount"}, nets, TDConfig(0.5))
    assert one_step.item() == pytest.approx(plain.item(), rel=1e-6)
    assert loss.item() != pytest.approx(plain.item(), rel=1e-3)


def test_in_sample_kl_matches_definition_and_direction():
    q = torch.tensor([[1.0, 2.0, 30.0]])
    qh = torch.tensor([[0.0, 3.0, -50.0]])
    mask = torch.tensor([[True, True, False]])
    p = torch.softmax(torch.tensor([1.0, 2.0]), 0)
    r = torch.softmax(torch.tensor([0.0, 3.0]) / 2.0, 0)
    expected = float((p * (p.log() - r.log())).sum())  # KL(pi_theta || pi_hat)
    reverse = float((r * (r.log() - p.log())).sum())
    got = float(in_sample_kl(q, qh, mask, temperature=2.0))
    assert got == pytest.approx(expected, rel=1e-5)
    assert abs(got - reverse) > 1e-3
    # values outside dA(s) are ignored, a single in-sample action gives 0
    q2 = q.clone()
    q2[0, 2] = -1000.0
    assert float(in_sample_kl(q2, qh, mask, 2.0)) == pytest.approx(expected, rel=1e-5)
    one = torch.tensor([[False, True, False]])
    assert float(in_sample_kl(q, qh, one)) == pytest.approx(0.0, abs=1e-7)


def test_regularized_loss_is_td_plus_eta_kl_and_eta_zero_is_dqn():
    nets = QNets.build(3, 3, (8,), seed=1)
    batch = _batch(seed=1)
    td, _ = td_loss(batch, nets, TDConfig(0.9))
    kl = in_sample_kl(nets.q(batch["obs"]), batch["qhat"], batch["mask"]).mean()
    reg, info = regularized_td_loss(batch, nets, RegularizedTDConfig(0.9, eta=0.7))
    assert float(reg.detach()) == pytest.approx(float((td + 0.7 * kl).detach()), rel=1e-5)
    assert info["reg_loss"] == pytest.approx(float(kl.detach()), rel=1e-5)
    zero, _ = regularized_td_loss(batch, nets, RegularizedTDConfig(0.9, eta=0.0))
    assert float(zero.detach()) == pytest.approx(float(td.detach()), rel=1e-5)


def test_minimising_the_regulariser_pulls_pi_theta_to_pi_hat():
    nets = QNets.build(3, 3, (16,), seed=2)
    batch = _batch(B=8, seed=2)
    opt = torch.optim.Adam(nets.q.parameters(), lr=1e-2)
    for _ in range(400):
        kl = in_sample_kl(nets.q(batch["obs"]), batch["qhat"], batch["mask"]).mean()
        opt.zero_grad()
        kl.backward()
        opt.step()
    assert float(kl.detach()) < 1e-3
    m = batch["mask"]
    neg = torch.finfo(torch.float32).min
    pi = torch.softmax(nets.q(batch["obs"]).masked_fill(~m, neg), 1)
    ref = torch.softmax(batch["qhat"].masked_fill(~m, neg), 1)
    np.testing.assert_allclose(pi.detach().numpy(), ref.numpy(), atol=0.03)


def test_config_errors():
    with pytest.raises(ConfigError, match="eta >= 0"):
        RegularizedTDConfig(eta=-1.0)
    with pytest.raises(ConfigError, match="eps_end <= eps_start"):
        DQNConfig(eps_start=0.1, eps_end=0.5)
    with pytest.raises(ConfigError, match="network='rnn'|expected 'mlp' or 'cnn'"):
        DQNConfig(network="rnn")
    with pytest.raises(ConfigError, match=r"conv_channels=\(16, 0\): expected a tuple of positive"):
        DQNConfig(conv_channels=(16, 0))
    with pytest.raises(ConfigError, match="the CNN needs at least one layer"):
        DQNConfig(network="cnn", conv_channels=())
    with pytest.raises(ConfigError, match="n_step=0: expected >= 1"):
        DQNConfig(n_step=0)
    with pytest.raises(ConfigError, match="feedback_every=0: expected >= 1"):
        DiscreteAgentConfig(feedback_every=0)


def test_cnn_layers_follow_the_config_and_default_keeps_its_parameter_names():
    env = gym.make("pbrl/Sokoban-Push-5x5-1-v0", observation="one_hot")
    default = TrueRewardDQN(env, DiscreteAgentConfig(dqn=DQNConfig(network="cnn")))
    shapes = {k: tuple(v.shape) for k, v in default.nets.q.state_dict().items()}
    assert shapes == {
        "net.0.weight": (32, 7, 3, 3), "net.0.bias": (32,),
        "net.2.weight": (64, 32, 3, 3), "net.2.bias": (64,),
        "net.5.weight": (256, 64 * 25), "net.5.bias": (256,),
        "net.7.weight": (8, 256), "net.7.bias": (8,),
    }  # fmt: skip
    small = DQNConfig(network="cnn", conv_channels=(8, 8, 8), conv_hidden=(16, 12))
    agent = TrueRewardDQN(env, DiscreteAgentConfig(dqn=small, seed_steps=10))
    convs = [m for m in agent.nets.q.net if isinstance(m, torch.nn.Conv2d)]
    linears = [m for m in agent.nets.q.net if isinstance(m, torch.nn.Linear)]
    assert [m.out_channels for m in convs] == [8, 8, 8]
    assert [(m.in_features, m.out_features) for m in linears] == [(200, 16), (16, 12), (12, 8)]
    obs, _ = env.reset(seed=0)
    assert agent.learn(40).q_values(obs).shape == (1, 8)


def test_agents_check_spaces_and_preference_env():
    with pytest.raises(SpaceError, match="expected a Discrete action space"):
        TrueRewardDQN(gym.make("Pendulum-v1"))
    with pytest.raises(ConfigError, match="expected a pbrl_gym.PreferenceEnv"):
        STARDQN(gym.make("FrozenLake-v1"))
    with pytest.raises(SpaceError, match=r"network='cnn' expects .* \(H, W, C\)"):
        TrueRewardDQN(gym.make("FrozenLake-v1"), DiscreteAgentConfig(dqn=DQNConfig(network="cnn")))


def test_registered_for_discrete_action_spaces():
    assert {"star-discrete", "pebble-discrete", "dqn-true"} <= set(registry.algos_for("discrete"))
    assert registry.get("star-discrete") is STARDQN
    assert registry.get("pebble-discrete") is PEBBLEDQN


def _pref_env(env_id="pbrl/Sokoban-Push-5x5-1-v0", labels=20, seed=0):
    return pbrl_gym.PreferenceEnv(
        gym.make(env_id),
        segment_length=10,
        teacher=pbrl_gym.ScriptedTeacher(),
        queries_per_feedback=10,
        max_feedback=labels,
        reward_updates=5,
        seed=seed,
    )


def _star_cfg(**kw):
    base = dict(dqn=TINY, seed_steps=100, pretrain_steps=100, feedback_every=100, log_every=50)
    base.update(kw)
    return DiscreteAgentConfig(**base)


def test_star_relabels_graph_on_every_reward_update_and_backs_up_q_hat():
    env = _pref_env()
    events = []
    agent = STARDQN(env, _star_cfg(), seed=0)
    agent.learn(400, logger=lambda ev, step, info: events.append((ev, step, info)))
    assert env.num_queries == 20
    feedback = [e for e in events if e[0] == "feedback"]
    assert [e[1] for e in feedback] == [200, 300]
    # every stored reward is r-hat(s, a) of the current reward model, in units of its RMS
    batch = agent.memory.sample(256, np.random.default_rng(0))
    expected = env.reward_model.relabel(batch["obs"], batch["act"]) * agent.reward_scale
    np.testing.assert_allclose(batch["reward"], expected, rtol=1e-4, atol=1e-5)
    assert np.abs(agent.memory.q).sum() > 0  # Eq. (11) ran
    train = [e[2] for e in events if e[0] == "train" and e[1] > 200]
    assert train and all("reg_loss" in t for t in train)
    # labels given by hand also relabel the memory
    agent.memory.reward[:] = 123.0
    env.give_feedback(env.query(2), [0.0, 1.0])
    env.train_reward()
    assert not np.any(agent.memory.reward[agent.memory.mask] == 123.0)


def test_learned_rewards_are_stored_in_units_of_their_rms():
    env = _pref_env()
    agent = PEBBLEDQN(env, _star_cfg(), seed=0)
    agent.learn(250)  # relabelled at step 200, then 50 steps stored at the same scale
    model = env.reward_model
    n = agent.memory.size
    raw = model.relabel(agent.memory.obs[agent.memory.src[:n]], agent.memory.act[:n])
    assert agent.reward_scale != 1.0
    np.testing.assert_allclose(
        agent.memory.transition_reward[:n], raw * agent.reward_scale, rtol=1e-4, atol=1e-5
    )
    agent.relabel()  # the scale is recomputed from the raw rewards, not compounded
    stored = agent.memory.transition_reward[: agent.memory.size]
    assert np.sqrt(np.mean(stored.astype(np.float64) ** 2)) == pytest.approx(1.0, rel=1e-4)
    np.testing.assert_allclose(stored, raw * agent.reward_scale, rtol=1e-4, atol=1e-5)
    # off: the reward model's output as it is
    env = _pref_env()
    agent = PEBBLEDQN(env, _star_cfg(normalize_reward=False), seed=0)
    agent.learn(250)
    n = agent.memory.size
    raw = env.reward_model.relabel(agent.memory.obs[agent.memory.src[:n]], agent.memory.act[:n])
    assert agent.reward_scale == 1.0
    np.testing.assert_allclose(agent.memory.transition_reward[:n], raw, rtol=1e-4, atol=1e-5)


def test_pebble_has_no_regulariser_and_true_dqn_uses_true_reward():
    env = _pref_env()
    events = []
    PEBBLEDQN(env, _star_cfg(), seed=0).learn(
        300, logger=lambda ev, step, info: events.append((ev, info))
    )
    assert not any("reg_loss" in i for ev, i in events if ev == "train")
    env = _pref_env()
    agent = TrueRewardDQN(env, DiscreteAgentConfig(dqn=TINY, seed_steps=50), seed=0)
    agent.learn(300)
    assert env.num_queries == 0
    b = agent.memory.sample(256, np.random.default_rng(0))
    allowed = np.array([-0.1, 0.9, 10.9, -1.1], np.float32)
    assert np.isclose(b["reward"][:, None], allowed[None]).any(axis=1).all()


def test_save_load_resume_keeps_counts_and_does_not_relabel_twice(tmp_path):
    env = _pref_env(labels=30)
    agent = STARDQN(env, _star_cfg(), seed=3)
    agent.learn(350)
    assert env.num_queries == 20
    path = tmp_path / "checkpoint.pt"
    agent.save(path)
    env2 = _pref_env(labels=30, seed=9)
    loaded = registry.load(path, env=env2)
    assert isinstance(loaded, STARDQN)
    assert loaded.num_steps == 350 and env2.num_queries == 20 and env2.num_feedback == 20
    assert loaded.reward_scale == agent.reward_scale != 1.0
    obs = np.stack([env2.reset(seed=s)[0] for s in range(8)])
    np.testing.assert_array_equal(loaded.predict(obs), agent.predict(obs))
    assert loaded.memory.num_edges == agent.memory.num_edges
    # the resumed run starts a new episode: multi-step returns stop at the last saved step
    newest = (loaded.memory.pos - 1) % loaded.memory.cfg.capacity
    assert loaded.memory.episode_end[newest]
    n = len(agent.memory)
    np.testing.assert_array_equal(
        loaded.memory.episode_end[: n - 1], agent.memory.episode_end[: n - 1]
    )
    loaded.learn(420)  # one more round is due at step 400
    assert loaded.num_steps == 420 and env2.num_queries == 30
    # a checkpoint of another format version is refused with one clear error
    old = {**agent.state_dict(), "format": 1}
    with pytest.raises(CheckpointError, match="STARDQN checkpoint has format version 1; this"):
        STARDQN.from_checkpoint(old, env=_pref_env(labels=30, seed=9))


def test_a_checkpoint_from_before_temperature_units_keeps_the_scaled_units():
    agent = STARDQN(_pref_env(labels=30), _star_cfg(), seed=3)
    assert agent.cfg.temperature_units == "reward_model"
    state = agent.state_dict()
    del state["config"]["temperature_units"]  # as an earlier version wrote it
    loaded = STARDQN.from_checkpoint(state, env=_pref_env(labels=30, seed=9))
    assert loaded.cfg.temperature_units == "scaled"


def test_same_seed_same_agent():
    def run():
        agent = TrueRewardDQN(
            gym.make("FrozenLake-v1"), DiscreteAgentConfig(dqn=TINY, seed_steps=50), seed=5
        )
        agent.learn(300)
        with torch.no_grad():
            return agent.nets.q(agent._encode(np.arange(16))).numpy()

    np.testing.assert_array_equal(run(), run())


@pytest.mark.parametrize("n_step", [1, 3])
def test_true_reward_dqn_learns_deterministic_frozen_lake(n_step):
    env = gym.make("FrozenLake-v1", is_slippery=False)
    dqn = DQNConfig(hidden_sizes=(64, 64), batch_size=64, eps_decay_steps=2500, n_step=n_step)
    cfg = DiscreteAgentConfig(dqn=dqn, seed_steps=500)
    agent = TrueRewardDQN(env, cfg, seed=0).learn(5000)
    obs, _ = env.reset(seed=0)
    total, done = 0.0, False
    while not done:
        obs, r, terminated, truncated, _ = env.step(agent.predict(obs))
        total, done = total + r, terminated or truncated
    assert total == 1.0  # the greedy policy reaches the goal (a random one almost never does)


def test_predict_accepts_flattened_observations_and_critic_view():
    env = gym.make("pbrl/Sokoban-Push-5x5-1-v0")
    agent = TrueRewardDQN(env, DiscreteAgentConfig(dqn=TINY, seed_steps=10), seed=0)
    obs = np.stack([env.reset(seed=s)[0] for s in range(5)])
    greedy = agent.predict(obs)
    assert greedy.shape == (5,) and greedy.dtype == np.int64
    np.testing.assert_array_equal(agent.predict(obs.reshape(5, -1)), greedy)
    assert agent.predict(obs[0].reshape(-1)) == greedy[0] == agent.predict(obs[0])
    flat = torch.as_tensor(obs.reshape(5, -1))
    np.testing.assert_array_equal(agent.backbone.policy_action(flat).numpy(), greedy)
    q = agent.backbone.q_value(flat, torch.as_tensor(greedy))
    torch.testing.assert_close(q, agent.q_values(obs).max(dim=1).values)
    assert agent.backbone.cfg.gamma == agent.cfg.dqn.gamma
    with pytest.raises(SpaceError, match=r"shape \(5, 5, 3\)"):
        agent.predict(np.zeros((2, 7)))


def test_load_without_env_needs_env_spec(tmp_path):
    agent = TrueRewardDQN(gym.make("FrozenLake-v1"), DiscreteAgentConfig(dqn=TINY, seed_steps=10))
    agent.learn(20)
    agent.save(tmp_path / "c.pt")
    with pytest.raises(ConfigError, match="records no env_spec"):
        registry.load(tmp_path / "c.pt")
    cfg = agent.cfg.scaled((8, 8), 4)
    assert cfg.dqn.hidden_sizes == (8, 8) and cfg.dqn.batch_size == 4
    assert cfg.paper_scale().dqn.hidden_sizes == (1024, 1024)


@pytest.mark.parametrize("env_id", ["FrozenLake-v1", "CliffWalking-v1", "Taxi-v4"])
def test_star_runs_on_discrete_observation_envs(env_id):
    env = _pref_env(env_id, labels=10)
    cfg = _star_cfg(seed_steps=40, pretrain_steps=40, feedback_every=40)
    agent = STARDQN(env, cfg, seed=0).learn(160)
    assert env.num_queries == 10 and agent.memory.num_vertices > 1
    obs, _ = env.reset(seed=0)
    assert env.action_space.contains(agent.predict(obs))


def test_double_q_target_uses_online_argmax_and_target_value():
    nets = QNets.build(3, 3, (8,), seed=0)
    g = torch.Generator().manual_seed(0)
    with torch.no_grad():
        for p in nets.target.parameters():
            p.add_(0.5 * torch.randn(p.shape, generator=g))
    batch = _batch()
    loss, _ = td_loss(batch, nets, TDConfig(gamma=0.5, double_q=True))
    with torch.no_grad():
        q = nets.q(batch["obs"])[torch.arange(4), batch["act"]]
        chosen = nets.q(batch["next_obs"]).argmax(1)
        v = nets.target(batch["next_obs"])[torch.arange(4), chosen]
        y = batch["reward"] + 0.5 * (1 - batch["terminated"]) * v
        plain_v = nets.target(batch["next_obs"]).max(1).values
    assert float(loss.detach()) == pytest.approx(float(((q - y) ** 2).mean()), rel=1e-5)
    assert bool((v <= plain_v + 1e-6).all()) and not torch.equal(v, plain_v)
    loss.backward()
    assert all(p.grad is None for p in nets.target.parameters())


def test_double_q_reaches_the_regularized_loss_through_the_agent_config():
    cfg = DiscreteAgentConfig(dqn=DQNConfig(hidden_sizes=(8,), double_q=True), seed_steps=5)
    agent = TrueRewardDQN(gym.make("FrozenLake-v1"), cfg, seed=0)
    assert agent.loss_cfg.double_q and agent.loss_cfg.gamma == cfg.dqn.gamma
    assert DiscreteAgentConfig.from_dict(cfg.to_dict()) == cfg


def _scaled_copy(nets, c):
    """``nets`` whose Q_theta outputs are ``c`` times larger (the last layer scaled)."""
    import copy

    out = copy.deepcopy(nets)
    last = [m for m in out.q.modules() if isinstance(m, torch.nn.Linear)][-1]
    with torch.no_grad():
        last.weight.mul_(c)
        last.bias.mul_(c)
    return out


def test_the_regulariser_reads_values_in_the_reward_models_units():
    nets, batch, c = QNets.build(3, 3, (8,), seed=3), _batch(seed=3), 9.0
    cfg = RegularizedTDConfig(0.9, eta=1.0, temperature=2.0)
    _, plain = regularized_td_loss(batch, nets, cfg)
    # the same values stored c times larger (normalize_reward's factor), told so by the batch
    scaled = {**batch, "qhat": c * batch["qhat"], "reward_scale": torch.tensor(c)}
    _, info = regularized_td_loss(scaled, _scaled_copy(nets, c), cfg)
    assert info["reg_loss"] == pytest.approx(plain["reg_loss"], rel=1e-4)
    kl = in_sample_kl(c * nets.q(batch["obs"]), c * batch["qhat"], batch["mask"], 2.0).mean()
    _, sharp = regularized_td_loss({**scaled, "reward_scale": torch.tensor(1.0)},
                                   _scaled_copy(nets, c), cfg)  # fmt: skip
    assert sharp["reg_loss"] == pytest.approx(float(kl.detach()), rel=1e-4)
    assert sharp["reg_loss"] > 2 * plain["reg_loss"]  # in scaled units: c-times sharper


def test_star_passes_its_reward_scale_to_the_regulariser_unless_told_scaled():
    env = _pref_env()
    agent = STARDQN(env, _star_cfg(), seed=0).learn(250)
    assert agent.cfg.temperature_units == "reward_model" and agent.reward_scale != 1.0
    assert float(agent._batch(1)["reward_scale"]) == pytest.approx(agent.reward_scale)
    scaled = STARDQN(_pref_env(), _star_cfg(temperature_units="scaled"), seed=0).learn(20)
    assert "reward_scale" not in scaled._batch(1)  # the values as stored
    with pytest.raises(ConfigError, match=r"temperature_units='raw': expected 'reward_model'"):
        DiscreteAgentConfig(temperature_units="raw")


@pytest.mark.parametrize(
    ("make", "match"),
    [
        (lambda: DQNConfig(grad_clip=-1.0), r"DQNConfig.grad_clip=-1.0: expected .* > 0"),
        (lambda: DQNConfig(grad_clip=0.0), r"DQNConfig.grad_clip=0.0: expected .* > 0"),
        (lambda: DQNConfig(grad_clip=float("nan")), r"grad_clip=nan: expected"),
        (lambda: DiscreteAgentConfig(entropy_particles=-5), r"entropy_particles=-5: expected >= 1"),
        (lambda: DiscreteAgentConfig(queries_per_feedback=0),
         r"queries_per_feedback=0: expected None .* or >= 1"),
    ],
)  # fmt: skip
def test_settings_that_would_silently_break_training_are_refused(make, match):
    with pytest.raises(ConfigError, match=match):
        make()


def test_a_checkpoint_loaded_into_another_env_names_both_envs_and_their_spaces():
    agent = TrueRewardDQN(gym.make("pbrl/Sokoban-Push-5x5-1-v0", observation="one_hot"),
                          DiscreteAgentConfig(dqn=TINY, seed_steps=10), seed=0)  # fmt: skip
    agent.learn(20)
    state = agent.state_dict()
    with pytest.raises(CheckpointError, match=(
        r"trained on pbrl/Sokoban-Push-5x5-1-v0 \(observations Box\(shape=\(5, 5, 7\), "
        r"dtype=float32\), actions Discrete\(8\)\); the env given, pbrl/Sokoban-Push-6x6-1-v0, "
        r"has observations Box\(shape=\(6, 6, 3\)"
    )):  # fmt: skip
        TrueRewardDQN.from_checkpoint(state, env=gym.make("pbrl/Sokoban-Push-6x6-1-v0"))
    with pytest.raises(CheckpointError, match=r"pbrl/Craft-StripShaped-v0, has .* Discrete\(11\)"):
        TrueRewardDQN.from_checkpoint(state, env=gym.make("pbrl/Craft-StripShaped-v0"))
    with pytest.raises(CheckpointError, match="TrueRewardDQN.load_state_dict: the checkpoint"):
        TrueRewardDQN(gym.make("FrozenLake-v1"), agent.cfg).load_state_dict(state)
    # a checkpoint without the record (older ones): the memory's check names the shapes
    legacy = {k: v for k, v in state.items() if k != "env_spaces"}
    with pytest.raises(
        ConfigError, match=r"observations of shape \(5, 5, 7\) .* shape \(6, 6, 3\)"
    ):
        TrueRewardDQN.from_checkpoint(legacy, env=gym.make("pbrl/Sokoban-Push-6x6-1-v0"))
    same = TrueRewardDQN.from_checkpoint(
        state, env=gym.make("pbrl/Sokoban-Push-5x5-1-v0", observation="one_hot")
    )
    assert same.memory.num_edges == agent.memory.num_edges
