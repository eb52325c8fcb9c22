"""MKL against oneDNN for the networks' layers: GEMM rates, a SAC update, a reward-model step.

Three parts, one torch thread, figures printed and written to ``docs/results/speed_linear.json``:

- ``products``: microseconds and GFLOP/s of the forward product ``x @ W.T + b`` for the
  agents' layer shapes (batch 256 through a 2x256 critic, the 16-row and 1-row cases), with
  ``nn.functional.linear`` (MKL) and with :func:`pbrl_gym.onednn.linear` (oneDNN above its
  size threshold); best of ``--repeats`` rounds of 0.2 s
  (``bench_inference.best_of``).
- ``update``: milliseconds per SAC update (batch 256, 2x256 networks, HalfCheetah's sizes) with
  the oneDNN path on and off, alternating ``--rounds`` times in one process on the same agent
  state; the ratio is taken within each round and the median reported.
- ``ensemble``: milliseconds for one forward and backward pass of the default reward ensemble
  (3 members of 3x256) on one training batch (128 pairs of two 50-step segments: 12,800 rows
  of HalfCheetah's 24 features), with :func:`pbrl_gym.onednn.baddbmm` on and off, alternating
  the same way.

Usage: python benchmarks/bench_linear.py [--rounds 12] [--repeats 7]
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys
import time
from datetime import UTC, datetime
from pathlib import Path

import torch
from bench_inference import best_of

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from agents.sac import SAC  # noqa: E402
from pbrl_gym import onednn as lin  # noqa: E402
from pbrl_gym.ensemble import EnsembleMLP  # noqa: E402

OUT = Path(__file__).resolve().parents[1] / "docs" / "results" / "speed_linear.json"
SHAPES = [(256, 23, 256), (256, 256, 256), (256, 256, 1), (16, 256, 256), (1, 256, 256)]


def products(repeats: int) -> list[dict]:
    rows = []
    gen = torch.Generator().manual_seed(0)
    for b, i, o in SHAPES:
        x, w, bias = (torch.randn(s, generator=gen) for s in ((b, i), (o, i), (o,)))
        mkl, fast = (
            1e6 * best_of(lambda f=f, x=x, w=w, bias=bias: f(x, w, bias), 0.2, repeats)
            for f in (torch.nn.functional.linear, lin.linear)
        )
        flop = 2 * b * i * o
        rows.append(
            {
                "rows x in x out": f"{b}x{i}x{o}",
                "mkl_us": mkl,
                "linear_us": fast,
                "mkl_gflops": flop / mkl / 1e3,
                "linear_gflops": flop / fast / 1e3,
                "onednn_path": b * i * o >= lin.MIN_MULTIPLY_ADDS,
            }
        )
        print(
            f"{b:>4}x{i:>3}x{o:>3}: nn.functional.linear {mkl:8.1f} us ({flop / mkl / 1e3:6.1f} "
            f"GFLOP/s)  linear {fast:8.1f} us ({flop / fast / 1e3:6.1f} GFLOP/s)",
            flush=True,
        )
    return rows


def alternate(step, rounds: int, per_round: int, label: str) -> dict:
    """Time ``step()`` with oneDNN off and on, alternating ``rounds`` times."""
    times: dict[str, list[float]] = {"mkl": [], "onednn": []}
    try:
        for _ in range(rounds):
            for name, enabled in (("mkl", False), ("onednn", True)):
                lin.set_enabled(enabled)
                step()  # one untimed call after each switch
                t = time.perf_counter()
                for _ in range(per_round):
                    step()
                times[name].append((time.perf_counter() - t) / per_round * 1e3)
    finally:
        lin.set_enabled(True)
    ratios = [m / o for m, o in zip(times["mkl"], times["onednn"], strict=True)]
    out = {
        "ms_per_call": times,
        "median_ms": {k: statistics.median(v) for k, v in times.items()},
        "speedup_median": statistics.median(ratios),
        "speedup_per_round": ratios,
    }
    print(
        f"{label}: MKL {out['median_ms']['mkl']:.2f} ms, oneDNN "
        f"{out['median_ms']['onednn']:.2f} ms (median of {rounds}); speed-up "
        f"{out['speedup_median']:.2f}x (per round {min(ratios):.2f}-{max(ratios):.2f})",
        flush=True,
    )
    return out


def update(rounds: int) -> dict:
    agent = SAC(17, 6, seed=0)
    gen = torch.Generator().manual_seed(1)
    batch = {
        "obs": torch.randn(256, 17, generator=gen),
        "act": torch.rand(256, 6, generator=gen) * 2 - 1,
        "reward": torch.randn(256, generator=gen),
        "next_obs": torch.randn(256, 17, generator=gen),
        "terminated": torch.zeros(256),
    }
    for _ in range(30):
        agent.update(batch)
    return alternate(lambda: agent.update(batch), rounds, 50, "SAC update")


def ensemble(rounds: int) -> dict:
    net = EnsembleMLP(24, (256, 256, 256), 3, torch.Generator().manual_seed(0))
    x = torch.randn(3, 12_800, 24, generator=torch.Generator().manual_seed(1))

    def step() -> None:
        net.zero_grad(set_to_none=True)
        net(x).sum().backward()

    return alternate(step, rounds, 3, "reward ensemble forward+backward, 12,800 rows")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--rounds", type=int, default=12)
    p.add_argument("--repeats", type=int, default=7)
    p.add_argument("--no-write", action="store_true", help="print only")
    args = p.parse_args()
    torch.set_num_threads(1)
    if not lin.onednn_available():
        raise SystemExit("this torch build has no oneDNN linear operator")
    result = {
        "date": datetime.now(UTC).isoformat(timespec="minutes"),
        "machine": f"{platform.processor() or platform.machine()}, torch {torch.__version__}",
        "threads": 1,
        "products": products(args.repeats),
        "update": update(args.rounds),
        "ensemble": ensemble(max(3, args.rounds // 2)),
    }
    if not args.no_write:
        OUT.write_text(json.dumps(result, indent=1) + "\n")
        print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
