"""Relabel a 1,000,000-transition offline dataset with the default reward ensemble.

Builds an :class:`agents.offline.OfflineDataset` of HalfCheetah-v5's shapes from random arrays,
then times :func:`agents.offline.relabel` against the online replay-buffer path
(:meth:`pbrl_gym.RewardModel.relabel` on the same arrays) and samples the process's resident
memory (``/proc/self/statm``, every 5 ms) during the offline relabel. Prints the figures and
writes ``benchmarks/results/offline_relabel.json``.

Usage: python benchmarks/bench_offline_relabel.py [--transitions 1000000]
"""

from __future__ import annotations

import argparse
import json
import os
import threading
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

from agents.offline import from_arrays, relabel
from pbrl_gym import RewardModel

_PAGE = os.sysconf("SC_PAGE_SIZE")


def _rss() -> int:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * _PAGE


class _PeakRSS:
    def __init__(self) -> None:
        self.peak, self._stop = _rss(), threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        while not self._stop.is_set():
            self.peak = max(self.peak, _rss())
            time.sleep(0.005)

    def __enter__(self) -> _PeakRSS:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--env", default="HalfCheetah-v5")
    parser.add_argument("--transitions", type=int, default=1_000_000)
    parser.add_argument("--chunk-size", type=int, default=65536)
    parser.add_argument("--out", default="benchmarks/results/offline_relabel.json")
    args = parser.parse_args()
    env = gym.make(args.env)
    n = args.transitions
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(n, *env.observation_space.shape)).astype(np.float32)
    act = rng.uniform(-1, 1, (n, *env.action_space.shape)).astype(np.float32)
    truncations = np.arange(n) % 1000 == 999
    ds = from_arrays(obs, act, np.zeros(n), np.zeros(n, bool), truncations, env=args.env)
    del obs
    model = RewardModel(ds.encoder, seed=0)
    relabel(ds, model, chunk_size=1000)  # warm-up
    base = _rss()
    with _PeakRSS() as peak:
        t0 = time.perf_counter()
        offline = relabel(ds, model, chunk_size=args.chunk_size)
        offline_s = time.perf_counter() - t0
    raw = ds.observations.reshape(n, -1)
    t1 = time.perf_counter()
    online = model.relabel(raw, ds.actions)  # its default chunks, as the replay buffer's path
    online_s = time.perf_counter() - t1
    np.testing.assert_allclose(offline, online, rtol=1e-5, atol=1e-6)
    fig = {
        "transitions": n,
        "env": args.env,
        "chunk_size": args.chunk_size,
        "torch_threads": torch.get_num_threads(),
        "offline_relabel_s": round(offline_s, 2),
        "online_relabel_s": round(online_s, 2),
        "dataset_mb": round(ds.nbytes / 2**20, 1),
        "relabel_extra_rss_mb": round((peak.peak - base) / 2**20, 1),
    }
    fig["extra_rss_over_dataset"] = round(fig["relabel_extra_rss_mb"] / fig["dataset_mb"], 2)
    for k, v in fig.items():
        print(f"{k:>24}: {v}")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(fig, indent=2) + "\n")


if __name__ == "__main__":
    main()
