"""The off-policy PbRL loop: schedule, relabelling, checkpoints and resume."""

from __future__ import annotations

from dataclasses import replace

import gymnasium as gym
import numpy as np
import pytest
import torch

import agents
from agents import PEBBLE, STAR, AgentConfig, SACTrue
from agents.sac import SACConfig
from agents.td3 import TD3Config
from pbrl_gym import PreferenceEnv, ScriptedTeacher, find_preference_env
from pbrl_gym.errors import ConfigError, SpaceError

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _env(seed=0, max_feedback=30):
    return PreferenceEnv(gym.make("Pendulum-v1"), segment_length=10, teacher=ScriptedTeacher(),
                         max_feedback=max_feedback, reward_updates=5, seed=seed)  # fmt: skip


def _cfg(cls, **kw):
    base = dict(seed_steps=50, pretrain_steps=50, feedback_every=100)
    base.update(kw)
    return cls.default_config().scaled((32,), 32, **base)


def test_schedule_feedback_rounds_and_relabel():
    env = _env()
    events = []
    agent = STAR(env, _cfg(STAR), seed=0)
    agent.learn(350, logger=lambda e, s, i: events.append((e, s, dict(i))))
    fb = [(s, i) for e, s, i in events if e == "feedback"]
    assert [s for s, _ in fb] == [100, 200, 300]  # learn_start = 100, then every 100
    assert env.num_queries == 30 and fb[-1][1]["labels"] == env.num_feedback
    # the whole buffer carries the latest reward model's rewards
    n = agent.replay.size
    expected = env.reward_model.relabel(
        agent.replay.obs[:n], agent.to_env_action(agent.replay.act[:n])
    )
    np.testing.assert_allclose(agent.replay.reward[:n], expected, rtol=1e-5, atol=1e-6)
    assert agent.conservative is not None


@pytest.mark.parametrize("first", ["uniform", None])
def test_the_first_round_draws_uniformly_and_later_rounds_use_the_envs_sampler(first):
    env = _env()
    samplers = []
    request = env.request_feedback

    def recording(n=None, sampler=None):
        samplers.append(sampler)
        return request(n, sampler)

    env.request_feedback = recording
    STAR(env, replace(_cfg(STAR), first_round_sampler=first), seed=0).learn(350)
    assert samplers == [first, None, None]  # rounds at 100, 200, 300
    with pytest.raises(ConfigError, match=r"first_round_sampler='best': expected None or one"):
        replace(_cfg(STAR), first_round_sampler="best")


def _record_act_flag(agent, flag):
    """Wrap the backbone's ``act`` to record ``(step, kwargs[flag])`` at every call."""
    seen = []
    act = agent.backbone.act

    def recording(o, **kw):
        seen.append((agent.num_steps, kw.get(flag, False)))
        return act(o, **kw)

    agent.backbone.act = recording
    return seen


def test_pretrain_noise_applies_from_the_seed_steps_to_the_first_feedback():
    cfg = _cfg(STAR)
    cfg = replace(cfg, td3=replace(cfg.td3, pretrain_noise=0.5))
    agent = STAR(_env(), cfg, seed=0)
    flags = _record_act_flag(agent, "pretraining")
    agent.learn(160)
    assert flags[0] == (50, True) and len(flags) == 110  # the 50 seed steps act uniformly
    assert all(p == (t < 100) for t, p in flags)  # learn_start = 50 + 50


def test_final_noise_starts_at_the_last_feedback_round_and_changes_nothing_before():
    def run(final_noise):
        cfg = _cfg(STAR)
        cfg = replace(cfg, td3=replace(cfg.td3, final_noise=final_noise))
        agent = STAR(_env(max_feedback=20), cfg, seed=0)
        spent = _record_act_flag(agent, "labels_spent")
        agent.learn(320)
        return agent, spent

    late, spent = run(0.01)
    assert late.pref_env.num_queries == 20  # two rounds of 10, at steps 100 and 200
    assert spent[0] == (50, False) and len(spent) == 270
    assert all(s == (t >= 200) for t, s in spent)
    assert late.labels_spent
    plain, _ = run(None)
    n = late.replay.size
    # the same run until the last round (which comes before step 200's action), then apart
    np.testing.assert_array_equal(late.replay.act[:200], plain.replay.act[:200])
    assert not np.array_equal(late.replay.act[200:n], plain.replay.act[200:n])


def test_n_step_targets_reach_the_critics_and_not_q_xi_or_pretraining():
    agent = STAR(_env(), _cfg(STAR), seed=0)
    assert agent.backbone.cfg.n_step == 3  # TD3's default
    seen = {"backbone": [], "xi": []}
    backbone_update, xi_update = agent.backbone.update, agent.conservative.update
    agent.backbone.update = lambda b, r=None: (seen["backbone"].append(b), backbone_update(b, r))[1]
    agent.conservative.update = lambda b: (seen["xi"].append(b), xi_update(b))[1]
    agent.learn(160)
    pre, post = seen["backbone"][:49], seen["backbone"][50:]  # learn_start = 100
    assert all("discount" not in b for b in pre)  # pre-training: one-step entropy reward
    assert post and all("discount" in b for b in post)
    gamma = agent.backbone.cfg.gamma
    discounts = [round(float(d), 6) for b in post for d in b["discount"]]
    assert set(discounts) <= {round(gamma**k, 6) for k in (1, 2, 3)}
    # 3 steps ahead except where an episode ends sooner (shorter at its end)
    assert max(set(discounts), key=discounts.count) == round(gamma**3, 6)
    assert seen["xi"] and all("discount" not in b for b in seen["xi"])
    with pytest.raises(ConfigError, match="n_step=0: expected >= 1"):
        TD3Config(n_step=0)
    with pytest.raises(ConfigError, match="n_step >= 1; got 256, 2 and 0"):
        SACConfig(n_step=0)
    assert PEBBLE(_env(), _cfg(PEBBLE), seed=0).backbone.cfg.n_step == 1


@pytest.mark.parametrize("cls", [STAR, PEBBLE])
def test_critic_warmup_fits_critics_on_the_first_reward_and_leaves_the_actor(cls):
    agent = cls(_env(), _cfg(cls, critic_warmup=40), seed=0)
    agent.learn(100)  # the first feedback round (and the warm-up) happens at step 100
    xi = None if agent.conservative is None else agent.conservative.nets.q.state_dict()
    xi = None if xi is None else {k: v.clone() for k, v in xi.items()}
    updates, events = agent.backbone.updates, []
    agent.learn(101, logger=lambda e, s, i: events.append((e, dict(i))))
    # the warm-up's 40 critic steps, then the env step's own update
    assert agent.backbone.updates == updates + 40 + 1
    fb = [i for e, i in events if e == "feedback"]
    assert fb and fb[0]["warmup_steps"] == 40 and np.isfinite(fb[0]["warmup_critic_loss"])
    if xi is not None:
        after = agent.conservative.nets.q.state_dict()
        assert any(not torch.equal(xi[k], after[k]) for k in xi)
    # with the warm-up alone (no env step after it) the actor is untouched
    agent2 = cls(_env(), _cfg(cls, critic_warmup=40), seed=0)
    agent2.learn(100)
    before = [p.detach().clone() for p in agent2.backbone.nets.actor.parameters()]
    critic = [p.detach().clone() for p in agent2.backbone.nets.critic.parameters()]
    agent2.warmup_critics(10)
    nets = agent2.backbone.nets
    assert all(torch.equal(a, b) for a, b in zip(before, nets.actor.parameters(), strict=True))
    assert not all(torch.equal(a, b) for a, b in zip(critic, nets.critic.parameters(), strict=True))
    # later rounds do not warm up again
    agent.learn(201, logger=lambda e, s, i: events.append((e, dict(i))))
    fb = [i for e, i in events if e == "feedback"]
    assert len(fb) == 2 and "warmup_steps" not in fb[1]
    # None: half the transitions stored when the first round runs
    auto = cls(_env(), _cfg(cls, critic_warmup=None), seed=0)
    auto.learn(100)
    updates = auto.backbone.updates
    auto.learn(101)
    assert auto.backbone.updates == updates + 50 + 1
    with pytest.raises(ConfigError, match="critic_warmup=-1: expected >= 0"):
        AgentConfig(critic_warmup=-1)


class _SkipsFirstCall(ScriptedTeacher):
    """Skips every pair of its first call (a round that stores no label), then labels."""

    calls = 0

    def label(self, batch):
        self.calls += 1
        labels = super().label(batch)
        return np.full_like(labels, np.nan) if self.calls == 1 else labels


def test_an_empty_first_round_moves_the_warm_up_and_the_uniform_sampler_to_the_next(tmp_path):
    env = PreferenceEnv(gym.make("Pendulum-v1"), segment_length=10, teacher=_SkipsFirstCall(),
                        max_feedback=30, reward_updates=5, seed=0)  # fmt: skip
    samplers, request = [], env.request_feedback

    def recording(n=None, sampler=None):
        samplers.append(sampler)
        return request(n, sampler)

    env.request_feedback = recording
    agent = STAR(env, _cfg(STAR, critic_warmup=40), seed=0)
    events = []
    agent.learn(150, logger=lambda e, s, i: events.append((e, s, dict(i))))
    assert env.num_feedback == 0 and agent.schedule.started and not agent.schedule.trained
    agent.save(tmp_path / "ck.pt")  # a resumed run still owes the warm-up
    updates = agent.backbone.updates
    agent.learn(201, logger=lambda e, s, i: events.append((e, s, dict(i))))
    fb = [(s, i) for e, s, i in events if e == "feedback"]
    assert [s for s, _ in fb] == [200] and fb[0][1]["warmup_steps"] == 40
    assert agent.backbone.updates == updates + 40 + 51
    assert samplers == ["uniform", "uniform"]  # until a round has trained the model
    again = agents.load(tmp_path / "ck.pt", env=_env())
    assert again.schedule.started and not again.schedule.trained


def test_multi_dimensional_box_observations_are_relabelled_in_their_shape():
    base = gym.wrappers.ReshapeObservation(gym.make("Pendulum-v1"), (3, 1))
    env = PreferenceEnv(base, segment_length=10, teacher=ScriptedTeacher(), max_feedback=20,
                        reward_updates=5, seed=0)  # fmt: skip
    agent = STAR(env, _cfg(STAR), seed=0)
    agent.learn(150)  # the first round and its relabelling, at step 100
    n = agent.replay.size
    expected = env.reward_model.relabel(
        agent.replay.obs[:n].reshape(n, 3, 1), agent.to_env_action(agent.replay.act[:n])
    )
    assert env.num_feedback > 0
    np.testing.assert_allclose(agent.replay.reward[:n], expected, rtol=1e-5, atol=1e-6)


def test_configs_round_trip_and_unknown_fields_are_refused():
    cfg = AgentConfig(backbone="sac")
    assert AgentConfig.from_dict(cfg.to_dict()) == cfg
    saved = {**cfg.to_dict(), "td3": {**cfg.to_dict()["td3"], "noise": 0.1}}
    with pytest.raises(ConfigError, match="TD3Config: unknown field 'noise'"):
        AgentConfig.from_dict(saved)


def test_relabel_changes_rewards_after_feedback():
    env = _env()
    agent = PEBBLE(env, _cfg(PEBBLE), seed=0)
    agent.learn(99)
    before = agent.replay.reward[: agent.replay.size].copy()
    agent.learn(101)  # the first feedback round happens at step 100
    assert env.num_feedback > 0
    after = agent.replay.reward[: len(before)]
    assert not np.allclose(before, after)


def test_checkpoint_resume_keeps_what_the_uninterrupted_run_had_at_that_step(tmp_path):
    straight = STAR(_env(), _cfg(STAR), seed=0).learn(260)
    first = STAR(_env(), _cfg(STAR), seed=0).learn(180)
    path = tmp_path / "ckpt.pt"
    first.save(path)
    resumed = agents.load(path, env=_env())
    assert isinstance(resumed, STAR)
    assert resumed.num_steps == 180 and resumed.replay.size == 180
    assert resumed.pref_env.num_queries == first.pref_env.num_queries == 10
    obs = np.zeros((4, 3), np.float32)
    np.testing.assert_array_equal(resumed.predict(obs), first.predict(obs))
    resumed.learn(260)
    # Up to the checkpoint the resumed run holds exactly the straight run's data: replay rows,
    # labelled pairs and their labels. The simulator's mid-episode state is not in a
    # checkpoint, so at step 180 a new episode starts and the two runs part.
    for name in ("obs", "act", "next_obs"):
        np.testing.assert_array_equal(
            getattr(resumed.replay, name)[:180], getattr(straight.replay, name)[:180]
        )
    assert not np.array_equal(resumed.replay.obs[180], straight.replay.obs[180])
    mine, theirs = resumed.pref_env.preference_data(), straight.pref_env.preference_data()
    np.testing.assert_array_equal(mine.obs0[:10], theirs.obs0[:10])
    np.testing.assert_array_equal(mine.labels[:10], theirs.labels[:10])
    # labels are not spent twice: the resumed run asked exactly what the straight run asked
    assert resumed.pref_env.num_queries == straight.pref_env.num_queries == 20
    assert resumed.pref_env.num_feedback == straight.pref_env.num_feedback == 20
    assert resumed.num_steps == 260


def test_resume_at_the_first_round_queries_the_segments_recorded_before_the_checkpoint(tmp_path):
    straight = PEBBLE(_env(), _cfg(PEBBLE), seed=0).learn(101)
    first = PEBBLE(_env(), _cfg(PEBBLE), seed=0).learn(100)  # the first round is due at step 100
    first.save(tmp_path / "ckpt.pt")
    resumed = agents.load(tmp_path / "ckpt.pt", env=_env()).learn(101)
    assert resumed.pref_env.num_queries == straight.pref_env.num_queries == 10
    a, b = straight.pref_env.session.pairs(), resumed.pref_env.session.pairs()
    np.testing.assert_array_equal(a.obs0, b.obs0)
    np.testing.assert_array_equal(a.labels, b.labels)


def test_load_without_env_uses_env_spec(tmp_path):
    from agents.common.envs import make_env

    spec = {"env_id": "Pendulum-v1", "preference": {"segment_length": 10, "max_feedback": 10,
            "reward_updates": 2}, "seed": 0}  # fmt: skip
    agent = PEBBLE(make_env(**spec), _cfg(PEBBLE), seed=0, env_spec=spec).learn(120)
    agent.save(tmp_path / "a.pt")
    back = agents.load(tmp_path / "a.pt")
    assert back.num_steps == 120 and back.pref_env.num_feedback == agent.pref_env.num_feedback
    agent2 = PEBBLE(_env(), _cfg(PEBBLE), seed=0)
    agent2.save(tmp_path / "b.pt")
    with pytest.raises(ConfigError, match="pass env="):
        agents.load(tmp_path / "b.pt")


def test_same_seed_same_result():
    a = SACTrue(gym.make("Pendulum-v1"), _cfg(SACTrue, pretrain_steps=0), seed=1).learn(120)
    b = SACTrue(gym.make("Pendulum-v1"), _cfg(SACTrue, pretrain_steps=0), seed=1).learn(120)
    obs = np.ones((2, 3), np.float32)
    np.testing.assert_array_equal(a.predict(obs), b.predict(obs))
    np.testing.assert_array_equal(a.replay.reward[:120], b.replay.reward[:120])


def test_true_reward_agent_stores_true_reward():
    agent = SACTrue(_env(), _cfg(SACTrue, pretrain_steps=0), seed=0).learn(60)
    np.testing.assert_array_equal(agent.replay.reward[:60], agent.replay.true_reward[:60])


def test_errors():
    with pytest.raises(ConfigError, match="expected a pbrl_gym.PreferenceEnv"):
        STAR(gym.make("Pendulum-v1"), _cfg(STAR))
    with pytest.raises(SpaceError, match="Box action space"):
        SACTrue(gym.make("CartPole-v1"))
    with pytest.raises(ConfigError, match="backbone='ppo'"):
        AgentConfig(backbone="ppo")  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="feedback_every=0"):
        AgentConfig(feedback_every=0)


def test_config_dict_roundtrip_and_paper_scale():
    cfg = STAR.default_config()
    assert AgentConfig.from_dict(cfg.to_dict()) == cfg
    big = cfg.paper_scale()
    assert big.td3.hidden_sizes == (1024, 1024) and big.star.batch_size == 1024
    assert STAR.default_config().star.beta == 6.0 and STAR.default_config().star.eta == 0.1
    # the critic warm-up is STAR-on-TD3's default only (measured there)
    assert STAR.default_config().critic_warmup is None
    assert STAR.sac_config().critic_warmup == 0 and PEBBLE.default_config().critic_warmup == 0
    assert SACTrue.default_config().critic_warmup == 0
    assert find_preference_env(gym.wrappers.ClipAction(_env())) is not None
