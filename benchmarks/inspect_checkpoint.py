"""What a continuous-control checkpoint's policy and learned reward look like.

For ``pbrl-gym train`` checkpoints of learned-reward agents (STAR, PEBBLE): how often the
deterministic policy sits near the action bounds, whether the learned reward depends on the
action (the policy's, the replayed and uniformly random actions on the same states), and how
well the learned reward tracks the true one over the replay buffer and over its latest steps.

``--episodes`` scores every stored 1000-step episode under the checkpoint's final reward model:
how well the ensemble mean ranks the episodes by true return, and whether an ensemble-pessimistic
reward (mean - k * std over the members) ranks them better.

``--regularizer`` (STAR on TD3) compares the two terms of the actor's loss on replayed states: the
action gradient of ``min_j Q_theta(s, a)`` and that of the policy regulariser's ``Q_xi(s, a)`` at
``a = pi(s)``. When the two point the same way the regulariser mostly rescales the actor's
gradient; when they do not, it moves the actor towards other actions.

Usage:
    python benchmarks/inspect_checkpoint.py runs/star/checkpoint.pt
    python benchmarks/inspect_checkpoint.py --queries runs/star/checkpoint.pt   # query rounds
    python benchmarks/inspect_checkpoint.py --episodes runs/star/checkpoint.pt  # episode ranking
    python benchmarks/inspect_checkpoint.py --regularizer runs/star/checkpoint.pt  # PR vs critic
"""

from __future__ import annotations

import argparse
import json

import numpy as np
import torch

import agents
from agents.base import OffPolicyAgent

__all__ = ["agent_regularizer_alignment", "inspect", "main", "regularizer_alignment"]


def inspect(path: str, states: int = 3000, recent: int = 5000, seed: int = 0) -> dict[str, float]:
    """Figures of one checkpoint (see the module docstring)."""
    agent = agents.load(path)
    rep, n = agent.replay, agent.replay.size
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, n, states)
    obs, act = rep.obs[idx], rep.act[idx]
    with torch.no_grad():
        pi = agent.backbone.policy_action(torch.from_numpy(obs)).numpy()
    uniform = rng.uniform(-1.0, 1.0, act.shape).astype(np.float32)
    model = agent.pref_env.reward_model
    r = {k: model.predict(obs, agent.to_env_action(a)) for k, a in
         (("policy", pi), ("replay", act), ("uniform", uniform))}  # fmt: skip
    lo = max(0, n - recent)
    return {
        "steps": float(agent.num_steps),
        "labels": float(agent.pref_env.num_feedback),
        "policy_near_bound": float((np.abs(pi) > 0.9).mean()),
        "replay_near_bound": float((np.abs(rep.act[:n]) > 0.9).mean()),
        "r_hat_policy_actions": float(r["policy"].mean()),
        "r_hat_replay_actions": float(r["replay"].mean()),
        "r_hat_uniform_actions": float(r["uniform"].mean()),
        "corr_learned_true_replay": float(np.corrcoef(rep.reward[:n], rep.true_reward[:n])[0, 1]),
        "r_hat_recent_mean": float(rep.reward[lo:n].mean()),
        "r_hat_replay_mean": float(rep.reward[:n].mean()),
        "true_reward_recent_mean": float(rep.true_reward[lo:n].mean()),
    }


def query_rounds(path: str, per_round: int = 10) -> list[tuple[float, float]]:
    """For each feedback round of a checkpoint's labelled pairs (``per_round`` pairs each): the
    mean true return of the queried segments and the mean true-return gap within a pair. Gaps
    near zero mean the labels could not teach much."""
    pairs = torch.load(path, weights_only=False)["preference"]["pairs"]
    t0, t1 = pairs["true0"].sum(axis=1), pairs["true1"].sum(axis=1)
    return [
        (float(np.r_[t0[i : i + per_round], t1[i : i + per_round]].mean()),
         float(np.abs(t0[i : i + per_round] - t1[i : i + per_round]).mean()))
        for i in range(0, len(t0), per_round)
    ]  # fmt: skip


def _rank_corr(a: np.ndarray, b: np.ndarray) -> float:
    """Spearman's rank correlation (no ties expected in float returns)."""
    ra, rb = np.argsort(np.argsort(a)), np.argsort(np.argsort(b))
    return float(np.corrcoef(ra, rb)[0, 1])


def _pair_accuracy(true: np.ndarray, learned: np.ndarray, min_gap: float) -> float:
    """Share of episode pairs whose true returns differ by more than ``min_gap`` that the
    learned returns order the same way (NaN when there is no such pair)."""
    dt, dl = true[:, None] - true[None, :], learned[:, None] - learned[None, :]
    wide = dt > min_gap
    return float((dl[wide] > 0).mean()) if wide.any() else float("nan")


def episode_ranking(
    path: str,
    penalties: tuple[float, ...] = (0.0, 0.5, 1.0, 2.0, 4.0),
    episode_len: int = 1000,
    late_from: int = 30,
    min_gap: float = 20.0,
) -> dict[str, float]:
    """Rank correlation, over the stored episodes, of the true return with the final reward
    model's return ``sum(mean - k * std)`` for each penalty ``k`` (all episodes, and episodes
    from ``late_from`` on), the share of late episode pairs more than ``min_gap`` apart in true
    return that each orders correctly (unlike a rank correlation, it does not fall when the
    late episodes score alike), plus the best episode (by true return) against the last ten."""
    agent = agents.load(path)
    rep, n = agent.replay, agent.replay.size
    model = agent.pref_env.reward_model
    obs_feat = model.encoder.encode_obs(rep.obs[:n])
    act_feat = model.encoder.encode_act(agent.to_env_action(rep.act[:n]))
    x = np.concatenate([obs_feat, act_feat, np.zeros((n, 1), np.float32)], axis=1)
    members = model.member_rewards(x)
    e = n // episode_len
    per_episode = lambda v: v[: e * episode_len].reshape(e, episode_len).sum(axis=1)  # noqa: E731
    true = per_episode(rep.true_reward[:n])
    mean, std = per_episode(members.mean(0)), per_episode(members.std(0))
    late = np.arange(e) >= late_from
    out: dict[str, float] = {"episodes": float(e)}
    for k in penalties:
        out[f"rank_all_k{k:g}"] = _rank_corr(true, mean - k * std)
        out[f"rank_late_k{k:g}"] = _rank_corr(true[late], mean[late] - k * std[late])
        out[f"pairs_late_k{k:g}"] = _pair_accuracy(true[late], mean[late] - k * std[late], min_gap)
    best = int(np.argmax(true))
    out.update(best_episode=float(best), best_true=float(true[best]),
               best_learned=float(mean[best]), best_std=float(std[best]),
               last10_true=float(true[-10:].mean()), last10_learned=float(mean[-10:].mean()),
               last10_std=float(std[-10:].mean()))  # fmt: skip
    return out


def regularizer_alignment(path: str, states: int = 4096, seed: int = 0) -> dict[str, float]:
    """:func:`agent_regularizer_alignment` of the agent a checkpoint holds."""
    return agent_regularizer_alignment(agents.load(path), states, seed)


def agent_regularizer_alignment(
    agent: OffPolicyAgent, states: int = 4096, seed: int = 0
) -> dict[str, float]:
    """On ``states`` replayed states of a STAR agent on TD3: the mean cosine between the action
    gradients ``g_theta = d min_j Q_theta(s, a) / da`` and ``g_xi = d Q_xi(s, a) / da`` at
    ``a = pi(s)``, the share of states where they point the same way, the ratio of their norms,
    and the same cosine and norm ratio for the two terms' gradients on the actor's parameters
    (the regulariser's with its weight ``eta``)."""
    if agent.backbone.kind != "td3" or agent.conservative is None:
        raise ValueError(
            f"--regularizer expects STAR on TD3 with PR on; got backbone "
            f"{agent.backbone.kind!r} with PR {'on' if agent.conservative else 'off'}."
        )
    rep, n = agent.replay, agent.replay.size
    idx = np.random.default_rng(seed).integers(0, n, states)
    obs = torch.from_numpy(rep.obs[idx])
    nets, q_xi, eta = agent.backbone.nets, agent.conservative.nets.q, agent.conservative.cfg.eta
    mean = nets.actor(obs)  # pi(s), with the actor's graph
    a = mean.detach().requires_grad_(True)
    (g_theta,) = torch.autograd.grad(nets.critic.min(obs, a).sum(), a)
    (g_xi,) = torch.autograd.grad(q_xi(obs, a).sum(), a)
    cos = torch.nn.functional.cosine_similarity(g_theta, g_xi, dim=-1)
    params = [p for p in nets.actor.parameters() if p.requires_grad]

    def flat_grad(loss: torch.Tensor) -> torch.Tensor:
        grads = torch.autograd.grad(loss, params, retain_graph=True)  # the actor graph is shared
        return torch.cat([g.reshape(-1) for g in grads])

    p_theta = flat_grad(-nets.critic.min(obs, mean).mean())
    p_xi = flat_grad(-eta * q_xi(obs, mean).mean())
    return {
        "steps": float(agent.num_steps),
        "eta": float(eta),
        "action_cos": float(cos.mean()),
        "action_same_way": float((cos > 0).float().mean()),
        "action_norm_ratio_xi_theta": float(g_xi.norm(dim=-1).mean() / g_theta.norm(dim=-1).mean()),
        "param_cos": float(torch.nn.functional.cosine_similarity(p_theta, p_xi, dim=0)),
        "param_norm_ratio_reg_actor": float(p_xi.norm() / p_theta.norm()),
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("checkpoints", nargs="+")
    p.add_argument(
        "--queries", action="store_true",
        help="per feedback round: mean true return of the queried segments / gap in a pair",
    )  # fmt: skip
    p.add_argument(
        "--episodes", action="store_true",
        help="rank the stored episodes by the final learned reward, with ensemble pessimism",
    )  # fmt: skip
    p.add_argument(
        "--regularizer", action="store_true",
        help="STAR on TD3: how the policy regulariser's gradient relates to the critic's",
    )  # fmt: skip
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    for path in args.checkpoints:
        if args.queries:
            rounds = " ".join(f"{m:.2f}/{g:.2f}" for m, g in query_rounds(path))
            print(f"{path}: {rounds}")
            continue
        if args.regularizer:
            figures = regularizer_alignment(path)
            print(json.dumps({"checkpoint": path, **{k: round(v, 4) for k, v in figures.items()}}))
            continue
        if args.episodes:
            figures = episode_ranking(path)
            print(json.dumps({"checkpoint": path, **{k: round(v, 3) for k, v in figures.items()}}))
            continue
        print(json.dumps({"checkpoint": path, **{k: round(v, 4) for k, v in
                                                 inspect(path).items()}}))  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
