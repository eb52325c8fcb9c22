"""Steps/s and render frames/s of the envs ``pbrl_gym.suites.make`` returns.

For each example id this measures, on the current machine:

- ``steps/s``: random-action ``env.step`` calls per second without rendering (episodes are
  reset when they end; reset time is included), per wall-clock second and per CPU second of
  this process (the latter is less sensitive to other jobs on a shared machine);
- ``render fps``: ``env.render()`` calls per second for ``render_mode="rgb_array"`` at the
  default 128 x 128, interleaved with steps (the cost of recording a labelling clip is
  ``1/steps + 1/fps`` per frame), with the default ``fast_render=True`` (no shadows,
  reflections or anti-aliasing) and, for comparison, ``fast_render=False``.

Figures are printed and written to ``benchmarks/results/suites.json`` and ``suites.md``.

Usage::

    MUJOCO_GL=egl .venv/bin/python benchmarks/bench_suites.py            # all suites
    .venv/bin/python benchmarks/bench_suites.py --suites dmc metaworld --steps 500
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

from pbrl_gym.suites import make  # noqa: E402

SUITES: dict[str, list[str]] = {
    "gymnasium": ["HalfCheetah-v5"],
    "dmc": ["dm_control/cheetah-run-v0", "dm_control/walker-walk-v0"],
    "metaworld": [
        "metaworld/button-press-v3",
        "metaworld/window-open-v3",
        "metaworld/sweep-into-v3",
    ],
    "robosuite": ["robosuite/Lift-Panda", "robosuite/PickPlaceCan-Panda"],
    "robotics": ["PointMaze_UMaze-v3", "AntMaze_UMaze-v5", "FetchReach-v4"],
}
RESULTS = Path(__file__).parent / "results"


def _shape(space: gym.Space) -> str:
    if isinstance(space, gym.spaces.Box):
        return f"Box{tuple(space.shape)} {space.dtype}"
    return repr(space)


def steps_per_second(env: gym.Env, steps: int, seed: int = 0) -> tuple[float, float]:
    """Random-action steps per wall-clock second and per CPU second of this process."""
    env.reset(seed=seed)
    env.action_space.seed(seed)
    start, cpu = time.perf_counter(), time.process_time()
    for _ in range(steps):
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            env.reset()
    return steps / (time.perf_counter() - start), steps / (time.process_time() - cpu)


def render_fps(env: gym.Env, frames: int, seed: int = 0) -> tuple[float, float, tuple[int, ...]]:
    """``render()`` calls per wall-clock second and per CPU second (all of this process's
    threads, llvmpipe's included), one random step between frames (steps not timed)."""
    env.reset(seed=seed)
    env.action_space.seed(seed)
    frame = env.render()  # the first frame creates the GL context
    elapsed = cpu = 0.0
    for _ in range(frames):
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            env.reset()
        start, cpu_start = time.perf_counter(), time.process_time()
        frame = env.render()
        elapsed += time.perf_counter() - start
        cpu += time.process_time() - cpu_start
    return frames / elapsed, frames / cpu, tuple(np.shape(frame))


def measure(env_id: str, steps: int, frames: int) -> dict[str, Any]:
    """All figures of one env id."""
    start = time.perf_counter()
    env = make(env_id)
    make_s = time.perf_counter() - start
    row: dict[str, Any] = {
        "id": env_id,
        "obs": _shape(env.observation_space),
        "action": _shape(env.action_space),
        "max_episode_steps": env.spec.max_episode_steps if env.spec else None,
        "make_s": round(make_s, 2),
    }
    wall, per_cpu = steps_per_second(env, steps)
    row.update(steps_per_s=round(wall, 1), steps_per_cpu_s=round(per_cpu, 1))
    env.close()
    for fast in (True, False):
        kwargs = {"render_mode": "rgb_array"}
        if env_id in SUITES["gymnasium"]:
            kwargs.update(width=128, height=128)  # Gymnasium ids are passed through unchanged
            if not fast:
                continue
        else:
            kwargs["fast_render"] = fast
        env = make(env_id, **kwargs)
        fps, fps_cpu, shape = render_fps(env, frames)
        env.close()
        name = "render_fps" if fast else "render_fps_full_quality"
        row[name], row[f"{name}_per_cpu_s"] = round(fps, 1), round(fps_cpu, 1)
        row["frame"] = "x".join(map(str, shape))
    return row


def to_markdown(rows: list[dict[str, Any]], meta: dict[str, Any]) -> str:
    """The figures as a Markdown table."""
    lines = [
        f"Measured {meta['date']} on {meta['machine']} ({meta['cpus']} CPUs, load average "
        f"{meta['load_before']} before the run), MUJOCO_GL={meta['mujoco_gl']}.",
        "Full quality: shadows, reflections and 4x anti-aliasing on (`fast_render=False`).",
        "Per CPU-s: per second of CPU time used by this process (less sensitive to other load).",
        "",
        "| suite | id | observation | action | steps/s | steps per CPU-s "
        "| render fps (128x128) | frames per CPU-s | full-quality fps | make (s) |",
        "|---|---|---|---|---:|---:|---:|---:|---:|---:|",
    ]
    for row in rows:
        full = row.get("render_fps_full_quality")
        lines.append(
            f"| {row['suite']} | `{row['id']}` | {row['obs']} | {row['action']} "
            f"| {row['steps_per_s']:.0f} | {row['steps_per_cpu_s']:.0f} "
            f"| {row['render_fps']:.0f} | {row['render_fps_per_cpu_s']:.0f} "
            f"| {'' if full is None else f'{full:.0f}'} | {row['make_s']:.1f} |"
        )
    return "\n".join(lines) + "\n"


def main() -> None:
    """Measure, print and save."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--suites", nargs="*", default=list(SUITES), choices=list(SUITES))
    parser.add_argument("--steps", type=int, default=2000, help="timed steps per id")
    parser.add_argument("--frames", type=int, default=100, help="timed frames per id")
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args()
    meta = {
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        "machine": platform.processor() or platform.machine(),
        "cpus": os.cpu_count(),
        "load_before": round(os.getloadavg()[0], 2),
        "mujoco_gl": os.environ.get("MUJOCO_GL", ""),
        "steps": args.steps,
        "frames": args.frames,
    }
    rows = []
    for suite in args.suites:
        for env_id in SUITES[suite]:
            steps = args.steps if suite != "robosuite" else max(1, args.steps // 5)
            row = {"suite": suite, **measure(env_id, steps, args.frames)}
            rows.append(row)
            print(
                f"{env_id:32s} obs {row['obs']:22s} act {row['action']:20s} "
                f"{row['steps_per_s']:8.0f} steps/s ({row['steps_per_cpu_s']:.0f} per CPU-s) "
                f"{row['render_fps']:6.0f} fps ({row['render_fps_per_cpu_s']:.0f} per CPU-s) "
                f"({row.get('render_fps_full_quality', '-')} fps full quality)",
                flush=True,
            )
    meta["load_after"] = round(os.getloadavg()[0], 2)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "suites.json").write_text(json.dumps({"meta": meta, "rows": rows}, indent=2))
    (args.out / "suites.md").write_text(to_markdown(rows, meta))
    print(f"saved {args.out / 'suites.json'} and {args.out / 'suites.md'}")


if __name__ == "__main__":
    main()
