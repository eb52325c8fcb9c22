"""Options for the reward ensemble's forward pass, timed side by side.

The default ensemble (3 members of 3x256) on HalfCheetah-v5 features (D = 24), for one row (a
``PreferenceEnv`` step) and 16 rows (a vector env of 16), evaluated by:

- ``torch``: the training model, :meth:`RewardModel._forward` under ``torch.inference_mode``;
- ``numpy-pinned``: the stacked float32 NumPy pass (first layer of all members one matrix
  product, each later layer one batched ``matmul``) inside a BLAS one-thread pin per call;
- ``numpy``: the same without the pin;
- ``numba``: :meth:`EnsembleInference.step_reward`, one compiled call per row (one row only).

The options run in turn, ``--repeats`` rounds of ``--seconds`` each, and the fastest round
of each is reported. Two floors of this machine come with them: the time to read the
ensemble's float32 weights once (the least a one-row pass can cost, since every weight is used
once per row and they do not fit a core's L2 cache), and the time per row at the rate of a
large one-thread float32 matrix product (the least a many-row pass can cost), and the same
rate at the 16-row shape of a vector env's hidden layers, where it is lower.
Prints a table and writes ``docs/results/speed_inference.json``.

Usage: python benchmarks/bench_inference.py [--seconds 0.5] [--repeats 5]
"""

from __future__ import annotations

import argparse
import json
import os
import time
from collections.abc import Callable
from datetime import UTC, datetime
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

from pbrl_gym import RewardModel
from pbrl_gym._blas import single_threaded
from pbrl_gym.inference import HAVE_NUMBA
from pbrl_gym.spaces import FeatureEncoder

OUT = Path(__file__).resolve().parents[1] / "docs" / "results" / "speed_inference.json"


def options(model: RewardModel, rows: int) -> dict[str, Callable[[np.ndarray, np.ndarray], float]]:
    """Each option as ``f(obs_feat (rows, Do), act_feat (rows, Da))``."""
    inf = model._inference
    shift = torch.from_numpy(model.absorbing_reward)[:, None]

    def torch_path(o: np.ndarray, a: np.ndarray) -> np.ndarray:
        x = np.concatenate((o, a, np.zeros((len(o), 1), np.float32)), axis=1)
        with torch.inference_mode():
            return (model._forward(torch.from_numpy(x)) - shift).mean(0).numpy()

    def numpy_path(o: np.ndarray, a: np.ndarray) -> np.ndarray:
        x = np.concatenate((o, a, np.zeros((len(o), 1), np.float32)), axis=1)
        return (inf.members(x) - inf.absorbing_reward[:, None]).mean(0)

    out = {
        "torch": torch_path,
        "numpy-pinned": lambda o, a: single_threaded(numpy_path, o, a),
        "numpy": numpy_path,
    }
    if rows == 1 and HAVE_NUMBA:
        out["numba"] = lambda o, a: inf.step_reward(o[0], a[0])
    return out


def best_of(fn: Callable[[], object], seconds: float, repeats: int) -> float:
    """Fastest mean seconds per call of ``fn`` over ``repeats`` rounds of ``seconds``."""
    best = np.inf
    for _ in range(repeats):
        calls, t0 = 0, time.perf_counter()
        while calls < 3 or time.perf_counter() - t0 < seconds:
            fn()
            calls += 1
        best = min(best, (time.perf_counter() - t0) / calls)
    return best


def floors(model: RewardModel, seconds: float, repeats: int) -> dict[str, float]:
    """Weight bytes, the time to read them once, and the one-thread GEMM rate."""
    weights = [p.detach().numpy().astype(np.float32).ravel() for p in model.net.parameters()]
    flat = np.concatenate(weights)
    flops_per_row = 2.0 * sum(w.size for w in weights)  # one multiply-add per weight and row
    if HAVE_NUMBA:
        import numba

        @numba.njit(fastmath=True, cache=False)
        def read(x: np.ndarray) -> float:
            total = np.float32(0.0)
            for i in range(x.shape[0]):
                total += x[i]
            return total

        read(flat)
        read_s = best_of(lambda: read(flat), seconds, repeats)
    else:
        read_s = best_of(lambda: np.add.reduce(flat), seconds, repeats)
    a = np.random.default_rng(0).normal(size=(1024, 1024)).astype(np.float32)
    gemm_s = best_of(lambda: single_threaded(np.matmul, a, a), seconds, repeats)
    gflops = 2.0 * 1024**3 / gemm_s / 1e9
    # The same rate at a vector env's shape: one hidden layer of every member for 16 rows,
    # (M, 16, H) @ (M, H, H), by NumPy and by torch, one thread each; the faster one counts.
    m, h = model.config.ensemble_size, model.config.reward_hidden_sizes[-1]
    rng = np.random.default_rng(0)
    x16 = rng.normal(size=(m, 16, h)).astype(np.float32)
    w16 = rng.normal(size=(m, h, h)).astype(np.float32)
    t16 = (torch.from_numpy(x16), torch.from_numpy(w16))
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        np16 = best_of(lambda: single_threaded(np.matmul, x16, w16), seconds, repeats)
        torch16 = best_of(lambda: torch.bmm(*t16), seconds, repeats)
    finally:
        torch.set_num_threads(threads)
    gflops16 = 2.0 * m * 16 * h * h / min(np16, torch16) / 1e9
    return {"weight_bytes": float(flat.nbytes), "read_weights_us": 1e6 * read_s,
            "gemm_gflops_one_thread": gflops, "flops_per_row": flops_per_row,
            "gemm_floor_us_per_row": 1e6 * flops_per_row / (gflops * 1e9),
            "gemm16_numpy_us": 1e6 * np16, "gemm16_torch_us": 1e6 * torch16,
            "gemm16_gflops_one_thread": gflops16,
            "gemm16_floor_us_per_row": 1e6 * flops_per_row / (gflops16 * 1e9)}  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--env", default="HalfCheetah-v5")
    parser.add_argument("--seconds", type=float, default=0.5, help="per option and round")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--out", type=Path, default=OUT)
    args = parser.parse_args()
    env = gym.make(args.env)
    model = RewardModel(FeatureEncoder(env.observation_space, env.action_space), seed=0)
    rng = np.random.default_rng(0)
    results = []
    for rows in (1, 16):
        o = rng.normal(size=(rows, model.encoder.obs_dim)).astype(np.float32)
        a = rng.uniform(-1, 1, (rows, model.encoder.act_dim)).astype(np.float32)
        opts = options(model, rows)
        ref = np.atleast_1d(opts["torch"](o, a))
        best = {name: np.inf for name in opts}
        for _ in range(args.repeats):
            for name, fn in opts.items():
                np.testing.assert_allclose(np.atleast_1d(fn(o, a)), ref, atol=1e-5)
                calls = 0
                t0 = time.perf_counter()
                while calls < 3 or time.perf_counter() - t0 < args.seconds:
                    fn(o, a)
                    calls += 1
                best[name] = min(best[name], (time.perf_counter() - t0) / calls)
        for name, sec in best.items():
            results.append({"rows": rows, "option": name, "us_per_call": 1e6 * sec})
    print(f"{'rows':>4s} {'option':14s} {'us/call':>9s} {'us/row':>8s}")
    for r in results:
        us = r["us_per_call"]
        print(f"{r['rows']:4d} {r['option']:14s} {us:9.1f} {us / r['rows']:8.1f}")
    floor = floors(model, args.seconds, args.repeats)
    print(f"floors: reading the {floor['weight_bytes'] / 2**20:.2f} MiB of weights once "
          f"{floor['read_weights_us']:.1f} us; one-thread float32 GEMM "
          f"{floor['gemm_gflops_one_thread']:.0f} GFLOP/s, so {floor['flops_per_row'] / 1e6:.2f} "
          f"MFLOP per row take at least {floor['gemm_floor_us_per_row']:.1f} us")  # fmt: skip
    print(f"        at 16 rows (one hidden layer of all members: NumPy "
          f"{floor['gemm16_numpy_us']:.1f} us, torch {floor['gemm16_torch_us']:.1f} us) the "
          f"one-thread rate is {floor['gemm16_gflops_one_thread']:.0f} GFLOP/s, so at least "
          f"{floor['gemm16_floor_us_per_row']:.1f} us per row")  # fmt: skip
    summary = {
        "date": datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC"),
        "cpu_count": os.cpu_count(),
        "load_average_1m": os.getloadavg()[0],
        "env": args.env,
        "results": results,
        "floors": floor,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(summary, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
