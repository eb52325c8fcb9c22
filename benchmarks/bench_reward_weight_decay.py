"""Can weight decay stand in for the early stop of the reward fits? Offline, on cheetah-run gaits.

The early stop at 97% training accuracy leaves each member close to its random initialisation
(a few gradient steps per feedback round), and fitting past it ranks held-out behaviour worse
(``bench_reward_fit.py``). This asks whether a regularised fit does better: each row fits the
library's reward model (3 members, PMR margin 0.05) to the same 100 labels, with Adam replaced by
AdamW at weight decay ``wd`` (decoupled, ``w <- w - lr * wd * w`` per step), with or without the
early stop.

Data, from the real simulator and no agent (so no finished runs are needed): per data seed, 200
episodes of open-loop sinusoidal gaits (one frequency in 0.5-4 Hz, an amplitude in 0.2-1 and a
phase per joint, Gaussian action noise 0.1; true returns 0 to 150), 7 of uniform random
actions and 7 of small random actions (x0.1, a nearly still cheetah). Labelled pool: the first 40
gaits with true return below 80, 5 random and 5 still episodes. Labels: 10 rounds of 10 pairs
of 50-step segments drawn uniformly from the pool, labelled by the true reward, the model
retrained on all pairs after each round. Held out: the next 14 gaits below 80, 2 random, 2
still and every gait of return 90 or more (faster than anything labelled).

Printed per row, means over the fits (2 data seeds x 2 fit seeds): the Pearson correlation of
learned and true per-step reward, the rank correlation of the held-out episodes' learned and
true returns, ``fast_above`` (share of (fast, slower) episode pairs that the learned return
orders correctly), ``still_above`` (share of (still, moving-but-slow) pairs where the still
episode gets the higher learned return; lower is better), epochs per update. Saves
``benchmarks/results/reward_weight_decay.json``.

Usage: python -m benchmarks.bench_reward_weight_decay [--configs default,es-wd10,...]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

from agents.common.envs import make_base_env
from benchmarks.bench_reward_inputs import rank_correlation
from pbrl_gym.reward_model import PairTensors, RewardModel, RewardModelConfig, step_features
from pbrl_gym.spaces import FeatureEncoder

SEGMENT, EPISODE, DT = 50, 1000, 0.01
CONFIGS: dict[str, tuple[dict, float]] = {
    "default": ({}, 0.0),
    "es-wd10": ({}, 10.0),
    "full50": ({"early_stop_accuracy": None, "epochs": 50}, 0.0),
    "full50-wd1": ({"early_stop_accuracy": None, "epochs": 50}, 1.0),
    "full50-wd10": ({"early_stop_accuracy": None, "epochs": 50}, 10.0),
}
"""Named rows: (``RewardModelConfig`` overrides, AdamW weight decay; 0 keeps the model's Adam)."""


def episode(env, rng: np.random.Generator, kind: str, seed: int):
    """``(obs, act, true_reward)`` of one 1000-step episode of a ``kind`` of open-loop play."""
    obs, _ = env.reset(seed=seed)
    o, a_, r_ = [], [], []
    freq, amp, phase = rng.uniform(0.5, 4.0), rng.uniform(0.2, 1.0, 6), rng.uniform(0, 2 * np.pi, 6)
    for t in range(EPISODE):
        if kind == "random":
            a = rng.uniform(-1, 1, 6)
        elif kind == "still":
            a = rng.uniform(-1, 1, 6) * 0.1
        else:
            a = amp * np.sin(2 * np.pi * freq * t * DT + phase) + rng.normal(0, 0.1, 6)
        a = np.clip(a, -1, 1).astype(np.float32)
        o.append(obs)
        a_.append(a)
        obs, r, *_ = env.step(a)
        r_.append(r)
    return np.array(o, np.float32), np.array(a_, np.float32), np.array(r_, np.float32)


def collect(env, data_seed: int):
    """200 gaits, 7 random and 7 still episodes: ``(obs, act, reward, kind)`` stacked."""
    rng = np.random.default_rng(data_seed)
    eps = [episode(env, rng, "gait", 100_000 * (data_seed + 1) + i) for i in range(200)]
    eps += [
        episode(env, rng, k, 7 * (data_seed + 1) + j) for k in ("random", "still") for j in range(7)
    ]
    kind = np.array(["gait"] * 200 + ["random"] * 7 + ["still"] * 7)
    return (*(np.stack([e[i] for e in eps]) for i in range(3)), kind)


def run_data_seed(env, encoder, data_seed: int, names: list[str], fit_seeds) -> list[dict]:
    """The rows of ``names`` for one data seed: every config fitted once per fit seed."""
    obs_all, act_all, rew, kind = collect(env, data_seed)
    ret = rew.sum(1)
    gaits = np.where(kind == "gait")[0]
    slow, fast = gaits[ret[gaits] < 80], gaits[ret[gaits] >= 90]
    rnd, still = np.where(kind == "random")[0], np.where(kind == "still")[0]
    pool = np.concatenate([slow[:40], rnd[:5], still[:5]])
    hold = np.concatenate([slow[40:54], rnd[5:], still[5:], fast])
    n_pool = len(pool)
    obs = encoder.encode_obs(obs_all[pool].reshape(-1, obs_all.shape[-1])).reshape(
        n_pool, EPISODE, -1
    )
    act = encoder.encode_act(act_all[pool].reshape(-1, 6)).reshape(n_pool, EPISODE, -1)
    pool_rew = rew[pool]
    h_obs, h_act, h_ret = obs_all[hold], act_all[hold], ret[hold]
    is_fast, is_still = h_ret >= 90, np.isin(hold, still)
    win = np.arange(SEGMENT)
    rows = []
    for fs in fit_seeds:
        prng = np.random.default_rng((data_seed, fs))
        ep = prng.integers(0, n_pool, (2, 100))
        st = prng.integers(0, EPISODE - SEGMENT + 1, (2, 100))
        for name in names:
            overrides, wd = CONFIGS[name]
            start = time.perf_counter()
            model = RewardModel(encoder, RewardModelConfig(**overrides), seed=fs)
            if wd:
                model.optimizer = torch.optim.AdamW(
                    model.net.parameters(), lr=model.config.lr, weight_decay=wd
                )
            epochs = []
            for r in range(10):
                n = 10 * (r + 1)
                e0, e1 = ep[0, :n, None], ep[1, :n, None]
                s0, s1 = st[0, :n, None] + win, st[1, :n, None] + win
                none = np.zeros((n, SEGMENT), bool)
                x0 = step_features(obs[e0, s0], act[e0, s0], none)
                x1 = step_features(obs[e1, s1], act[e1, s1], none)
                labels = (pool_rew[e1, s1].sum(1) > pool_rew[e0, s0].sum(1)).astype(np.float32)
                info = model.train(PairTensors(*map(torch.from_numpy, (x0, x1, labels))))
                epochs.append(info["epochs"])
            pred = model.predict(h_obs.reshape(-1, h_obs.shape[-1]), h_act.reshape(-1, 6))
            pred = pred.reshape(len(hold), EPISODE)
            learned = pred.sum(1)
            row = {
                "data_seed": data_seed, "fit_seed": fs, "config": name,
                "pearson": float(np.corrcoef(pred.ravel(), rew[hold].ravel())[0, 1]),
                "rank_corr": rank_correlation(learned, h_ret),
                "fast_above": float((learned[is_fast][:, None] > learned[~is_fast][None]).mean()),
                "still_above": float(
                    (learned[is_still][:, None] > learned[~is_still & ~is_fast][None]).mean()
                ),
                "epochs": float(np.mean(epochs)),
                "seconds": time.perf_counter() - start,
            }  # fmt: skip
            print(json.dumps(row), flush=True)
            rows.append(row)
    return rows


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--configs", default=",".join(CONFIGS))
    parser.add_argument("--data-seeds", default="0,1")
    parser.add_argument("--fit-seeds", default="0,1")
    parser.add_argument(
        "--out", type=Path, default=Path(__file__).parent / "results" / "reward_weight_decay.json"
    )
    args = parser.parse_args(argv)
    names = args.configs.split(",")
    unknown = [n for n in names if n not in CONFIGS]
    if unknown:
        parser.error(f"unknown --configs {unknown}; expected names from {sorted(CONFIGS)}")
    torch.set_num_threads(1)
    env = make_base_env("dm_control/cheetah-run-v0")
    encoder = FeatureEncoder(env.observation_space, env.action_space)
    fit_seeds = [int(s) for s in args.fit_seeds.split(",")]
    rows = []
    for ds in (int(s) for s in args.data_seeds.split(",")):
        rows += run_data_seed(env, encoder, ds, names, fit_seeds)
    keys = ("pearson", "rank_corr", "fast_above", "still_above", "epochs")
    print("\n| config | " + " | ".join(keys) + " |\n|---|" + "---:|" * len(keys))
    summary = {}
    for name in names:
        mine = [r for r in rows if r["config"] == name]
        summary[name] = {k: float(np.mean([r[k] for r in mine])) for k in keys}
        print(f"| {name} | " + " | ".join(f"{summary[name][k]:.3f}" for k in keys) + " |")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"summary": summary, "fits": rows}, indent=2))


if __name__ == "__main__":
    main()
