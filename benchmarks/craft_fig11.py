"""Runner of ``benchmarks/protocols/craft_fig11.md``: STAR-discrete, discrete PEBBLE and the
true-reward DQN on the three CraftEnv tasks, one ``pbrl-gym train`` run at a time, seed-major.

A run whose folder holds ``eval.json``, or that the committed summary records as finished, is
skipped; one with ``config.json`` and
``checkpoint.pt`` but no ``eval.json`` is continued with ``pbrl-gym train --resume``. After
every run (and with ``--summary-only``) the finished runs are summarised into
``docs/results/craft_fig11.json`` and ``.csv``; raw folders stay under ``runs/``.

Two runners can share the runs (each takes a run by writing its pid to ``runner.lock`` in the
run's folder, and skips runs a live runner holds): start the second with ``--reverse``.

Example:
    python benchmarks/craft_fig11.py --stop-at 15:38
    python benchmarks/craft_fig11.py --reverse
    python benchmarks/craft_fig11.py --summary-only
    python benchmarks/craft_fig11.py --table
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

import pbrl_gym  # noqa: F401  (registers the ids)

ROOT = Path(__file__).resolve().parent.parent
RUNS = ROOT / "runs" / "craft_fig11"
RESULTS = ROOT / "docs" / "results"
TASKS = ("StripShaped", "BlockShaped", "SimpleTwoStory")
METHODS = ("star-discrete", "pebble-discrete", "dqn-true")
SEEDS = (0, 1, 2)
STEPS = 15_000
EVAL_EPISODES = 20
EVAL_SEED = 10_000 + STEPS  # pbrl-gym train evaluates at the end on seeds 10000 + steps + i


def run_dir(task: str, method: str, seed: int) -> Path:
    return RUNS / task / method / f"s{seed}"


def command(task: str, method: str, seed: int) -> list[str]:
    """The ``pbrl-gym train`` command line of one run."""
    cmd = [sys.executable, "-m", "pbrl_gym.cli", "train", "--env", f"pbrl/Craft-{task}-v0"]
    cmd += ["--algo", method, "--steps", str(STEPS), "--seed", str(seed)]
    if method != "dqn-true":
        cmd += ["--max-feedback", "1000", "--queries-per-feedback", "60"]
        cmd += ["--reward-updates", "50"]
    cmd += ["--eval-episodes", str(EVAL_EPISODES), "--no-rerun", "--no-progress"]
    # --overwrite: a folder without a checkpoint holds at most a stopped run's first steps
    return cmd + ["--out", str(run_dir(task, method, seed)), "--overwrite"]


def random_return(task: str) -> tuple[float, float]:
    """Uniformly random actions on the evaluation starts: (mean return, success rate)."""
    env = gym.make(f"pbrl/Craft-{task}-v0")
    rng = np.random.default_rng(0)
    returns, wins = [], []
    for i in range(EVAL_EPISODES):
        env.reset(seed=EVAL_SEED + i)
        total, done, terminated = 0.0, False, False
        while not done:
            _, r, terminated, truncated, _ = env.step(int(rng.integers(env.action_space.n)))
            total += r
            done = terminated or truncated
        returns.append(total)
        wins.append(float(terminated))
    return float(np.mean(returns)), float(np.mean(wins))


def read_run(path: Path) -> dict[str, float] | None:
    """Read-outs of a finished run, or None."""
    if not (path / "eval.json").exists():
        return None
    ev = json.loads((path / "eval.json").read_text())
    rows = [json.loads(line) for line in (path / "metrics.jsonl").read_text().splitlines()]
    episodes = [r for r in rows if r["event"] == "episode" and r["step"] > 0.8 * STEPS]
    times = [r["time"] for r in rows if "time" in r]
    labels = [r.get("labels", r.get("num_feedback")) for r in rows if r["event"] == "feedback"]
    preference = json.loads((path / "config.json").read_text()).get("preference")
    return {
        "margin": None if preference is None else preference["margin"],
        "eval_return": ev["eval/return_true"],
        "eval_success": ev["eval/success_rate"],
        "train_return_last20": float(np.mean([r["return_true"] for r in episodes])),
        "wall_s": max(times) if times else float("nan"),
        "labels": labels[-1] if labels and labels[-1] is not None else float("nan"),
    }


RUNNER_LOCK = "runner.lock"


def _claim(out: Path) -> bool:
    """Take ``out`` for this runner: False if a live runner holds it (its pid in the lock)."""
    out.mkdir(parents=True, exist_ok=True)
    lock = out / RUNNER_LOCK
    if lock.exists():
        try:
            os.kill(int(lock.read_text()), 0)
            return False
        except (ProcessLookupError, ValueError):
            lock.unlink()  # left by a runner that was stopped
    try:
        fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
    except FileExistsError:
        return False
    os.write(fd, str(os.getpid()).encode())
    os.close(fd)
    return True


def recorded_runs() -> dict[tuple[str, str, int], dict[str, object]]:
    """Finished runs of the committed summary, by (task, method, seed): a run whose raw folder
    is gone (a new machine) keeps its recorded read-outs instead of being run again."""
    path = RESULTS / "craft_fig11.json"
    if not path.exists():
        return {}
    runs = json.loads(path.read_text())["runs"]
    return {(r["task"], r["method"], r["seed"]): r for r in runs if r["finished"] and _current(r)}


def _current(row: dict[str, object]) -> bool:
    """False for a discrete PEBBLE run trained with STAR's preference margin (``pebble-discrete``
    did so before it took PEBBLE's margin of 0): such a run is run again."""
    return row["method"] != "pebble-discrete" or row.get("margin") == 0.0


def summarise() -> list[dict[str, object]]:
    recorded = recorded_runs()
    rows: list[dict[str, object]] = []
    for seed in SEEDS:
        for task in TASKS:
            for method in METHODS:
                res = read_run(run_dir(task, method, seed))
                if res is None and (task, method, seed) in recorded:
                    rows.append(recorded[(task, method, seed)])
                    continue
                rows.append({"task": task, "method": method, "seed": seed,
                             "finished": res is not None, **(res or {})})  # fmt: skip
    floors = {task: random_return(task) for task in TASKS}
    RESULTS.mkdir(parents=True, exist_ok=True)
    summary = {
        "protocol": "benchmarks/protocols/craft_fig11.md",
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        "steps": STEPS,
        "random": {t: {"eval_return": r, "eval_success": s} for t, (r, s) in floors.items()},
        "runs": rows,
    }
    (RESULTS / "craft_fig11.json").write_text(json.dumps(summary, indent=2) + "\n")
    keys = ["task", "method", "seed", "finished", "eval_return", "eval_success",
            "train_return_last20", "wall_s", "margin"]  # fmt: skip
    with open(RESULTS / "craft_fig11.csv", "w", newline="", encoding="utf-8") as f:
        writer = csv.DictWriter(f, fieldnames=keys, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)
    return rows


def _mean_std(values: list[float]) -> str:
    if not values:
        return "-"
    if len(values) == 1:
        return f"{values[0]:.2f}"
    return f"{np.mean(values):.2f} ± {np.std(values):.2f}"


def table() -> str:
    """Markdown table of ``docs/results/craft_fig11.json`` (finished seeds only)."""
    summary = json.loads((RESULTS / "craft_fig11.json").read_text())
    lines = [
        "| task | method | seeds finished | eval return | eval success | "
        "train return (last 20%) | wall s per run |",
        "|---|---|---|---|---|---|---|",
    ]
    for task in TASKS:
        for method in METHODS:
            runs = [r for r in summary["runs"] if r["task"] == task and r["method"] == method]
            done = [r for r in runs if r["finished"]]
            if not done:
                lines.append(f"| {task} | {method} | none (not yet run) | - | - | - | - |")
                continue
            seeds = ", ".join(str(r["seed"]) for r in done)
            cols = [_mean_std([float(r[k]) for r in done])
                    for k in ("eval_return", "eval_success", "train_return_last20")]  # fmt: skip
            wall = f"{np.mean([r['wall_s'] for r in done]):.0f}"
            lines.append(f"| {task} | {method} | {seeds} | {' | '.join(cols)} | {wall} |")
        rnd = summary["random"][task]
        lines.append(f"| {task} | uniform random | - | {rnd['eval_return']:.2f} | "
                     f"{rnd['eval_success']:.2f} | - | - |")  # fmt: skip
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--stop-at", default=None, help="HH:MM UTC after which no run starts")
    parser.add_argument("--summary-only", action="store_true")
    parser.add_argument(
        "--reverse", action="store_true", help="last run first (a second runner beside a first one)"
    )
    parser.add_argument("--table", action="store_true", help="print the summary as Markdown")
    args = parser.parse_args()
    if args.table:
        summarise()
        print(table())
        return
    if not args.summary_only:
        recorded = recorded_runs()
        order = [(seed, task, method) for seed in SEEDS for task in TASKS for method in METHODS]
        for seed, task, method in reversed(order) if args.reverse else order:
            out = run_dir(task, method, seed)
            if (out / "eval.json").exists() or (task, method, seed) in recorded:
                continue
            if args.stop_at and time.strftime("%H:%M", time.gmtime()) >= args.stop_at:
                print(f"{args.stop_at} UTC reached: not starting {out}", flush=True)
                break
            if not _claim(out):
                continue  # another runner has it
            if (out / "config.json").exists() and (out / "checkpoint.pt").exists():
                cmd = [sys.executable, "-m", "pbrl_gym.cli", "train", "--resume", str(out)]
            else:
                cmd = command(task, method, seed)
            print(time.strftime("%H:%M:%S"), " ".join(cmd[2:]), flush=True)
            start = time.time()
            proc = subprocess.run(cmd, cwd=ROOT, env=os.environ.copy(), check=False)
            print(f"  rc {proc.returncode}, {time.time() - start:.0f} s", flush=True)
            (out / RUNNER_LOCK).unlink(missing_ok=True)
            summarise()
    summarise()


if __name__ == "__main__":
    main()
