"""Pair STAR's stored reruns of seeds 22-28 with PEBBLE's one-type reruns (see PLAN.md).

Run from the repository root::

    PYTHONPATH=. python benchmarks/results/star_cheetah_100k_n3_pebble_one_type/pair.py

It reads every figure from the JSON files of the results folders and prints the paired
statistics of STAR - PEBBLE (50 episodes, the primary measure, and the runs' own 5 episodes),
and PEBBLE's reruns against its first runs on the other machine type.
"""

from __future__ import annotations

import json
from pathlib import Path

from benchmarks.paired import paired_summary

RESULTS = Path(__file__).resolve().parent.parent
HERE = Path(__file__).resolve().parent
SEEDS = range(22, 29)


def _load(path: Path) -> dict:
    return json.loads(path.read_text())


def star_50() -> dict[int, float]:
    """STAR's 50-episode means of its seven reruns on this machine type."""
    out = {}
    avg = RESULTS / "star_cheetah_100k_n3_policy_average"
    for name in ("avg_s21_22.json", "avg_s23_24.json", "avg_s25_26.json"):
        for run, r in _load(avg / name)["runs"].items():
            out[int(run.rsplit("-s", 1)[1])] = r["final"]["mean"]
    types = RESULTS / "star_cheetah_100k_n3_machine_types"
    for s in (27, 28):
        out[s] = _load(types / f"final_eval_50_s{s}.json")["runs"][f"noise0.2-s{s}"]["mean"]
    return {s: out[s] for s in SEEDS}


def star_5() -> dict[int, float]:
    """STAR's own 5-episode evaluations of the same reruns."""
    out = {}
    for s in SEEDS:
        folder = (
            "star_cheetah_100k_n3_machine_types"
            if s >= 27
            else "star_cheetah_100k_n3_policy_average"
        )
        out[s] = _load(RESULTS / folder / f"noise0.2-s{s}" / "eval.json")["eval/return_true"]
    return out


def pebble_50(path: Path) -> dict[int, float]:
    return {
        int(run.rsplit("-s", 1)[1]): r["mean"]
        for run, r in _load(path)["runs"].items()
        if run.startswith("pebble")
    }


def pebble_first_50() -> dict[int, float]:
    folder = RESULTS / "star_cheetah_100k_n3_noise0.2_to42seeds"
    out = pebble_50(folder / "final_eval_50_s22_26.json") | pebble_50(
        folder / "final_eval_50_s27_30.json"
    )
    return {s: out[s] for s in SEEDS}


def pebble_5(folder: Path) -> dict[int, float]:
    return {s: _load(folder / f"pebble-s{s}" / "eval.json")["eval/return_true"] for s in SEEDS}


def _line(name: str, a: dict[int, float], b: dict[int, float]) -> dict:
    p = paired_summary(a, b)
    diffs = " ".join(f"{d:+.1f}" for d in p["diff"])
    print(
        f"{name}: mean {p['mean']:+.1f}, ahead {p['ahead']}/{p['n']}, SE {p['se']:.1f}, "
        f"p {p['p']:.3f}  [{diffs}]"
    )
    return p


def main() -> None:
    s50, s5 = star_50(), star_5()
    p50: dict[int, float] = {}
    for s in SEEDS:
        p50 |= pebble_50(HERE / f"final_eval_50_pebble_s{s}.json")
    p5 = pebble_5(HERE)
    f50 = pebble_first_50()
    f5 = pebble_5(RESULTS / "star_cheetah_100k_n3_noise0.2_to42seeds")
    print("seed  " + " ".join(f"{s:>7d}" for s in SEEDS) + "     mean")
    for name, fig in (
        ("STAR 50", s50),
        ("PEBBLE 50", p50),
        ("PEBBLE first 50", f50),
        ("STAR 5", s5),
        ("PEBBLE 5", p5),
        ("PEBBLE first 5", f5),
    ):
        vals = [fig[s] for s in SEEDS]
        print(
            f"{name:<16}" + " ".join(f"{v:7.1f}" for v in vals) + f"  {sum(vals) / len(vals):7.1f}"
        )
    out = {
        "star_minus_pebble_50": _line("STAR - PEBBLE, 50 episodes (primary)", s50, p50),
        "star_minus_pebble_5": _line("STAR - PEBBLE, 5 episodes", s5, p5),
        "pebble_rerun_minus_first_50": _line("PEBBLE rerun - first run, 50 episodes", p50, f50),
        "pebble_rerun_minus_first_5": _line("PEBBLE rerun - first run, 5 episodes", p5, f5),
    }
    p = out["star_minus_pebble_50"]
    met = p["mean"] > 0 and p["p"] <= 0.05
    print(f"bar (mean > 0 and p <= 0.05 over 50 episodes): {'met' if met else 'not met'}")
    out["bar_met"] = met
    (HERE / "paired.json").write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
