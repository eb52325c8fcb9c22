"""Does this machine repeat a stored run? Rerun its command up to an event and compare.

A run of ``pbrl-gym train`` repeats event for event on one machine type. Across machine types
it can depart wherever torch's CPU kernels round differently: on cheetah-run that is the first
reward fit or the critic warm-up that follows it (``log1p``/``exp`` inside the preference loss
and STAR's ``Q_xi``), never the 10k steps of pre-training before them. A new run can only be
paired with a stored one, step for step, where the machine repeats it.

For each stored run folder this script rebuilds the run's :class:`agents.train.TrainSpec` from
``config.json``, trains it in a child process into ``--work``, and stops it at the first event
of kind ``--until`` (``feedback``: the first reward fit, with the warm-up's loss). It then
compares the logged events (every figure but ``time``) with the stored ``metrics.jsonl`` up to
that event, and reports ``repeats`` or where the rerun departs: the event, its step, and each
figure that differs, with both values.

Usage:
    python -m benchmarks.bench_rerun_match RUN_DIR... --out rerun_match.json
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import time
from dataclasses import fields, replace
from pathlib import Path

__all__ = ["compare_events", "load_events", "main", "rerun_until"]


def load_events(path: Path, running: bool = False) -> list[dict]:
    """The rows of a ``metrics.jsonl``, each without its wall-clock ``time``.

    With ``running``, the text after the last newline is skipped: a job still writing the file
    may have left it half written.
    """
    lines = path.read_text().split("\n")
    if running:
        lines = lines[:-1]
    rows = [json.loads(line) for line in lines if line.strip()]
    return [{k: v for k, v in r.items() if k != "time"} for r in rows]


def compare_events(new: list[dict], stored: list[dict]) -> dict:
    """Compare ``new`` with the first ``len(new)`` rows of ``stored``.

    Returns:
        ``{"compared": n, "repeats": bool}`` and, where they part, ``"departs"``: the index,
        event and step of the first differing row and ``{figure: [new, stored]}``.
    """
    if len(stored) < len(new):
        raise ValueError(f"the stored run logged {len(stored)} events; the rerun {len(new)}")
    for i, (a, b) in enumerate(zip(new, stored[: len(new)], strict=True)):
        if a != b:
            keys = sorted(set(a) | set(b))
            diff = {k: [a.get(k), b.get(k)] for k in keys if a.get(k) != b.get(k)}
            where = {"index": i, "event": a.get("event"), "step": a.get("step"), "figures": diff}
            return {"compared": len(new), "repeats": False, "departs": where}
    return {"compared": len(new), "repeats": True}


def _spec_from_config(config: dict, out: Path):
    from agents.train import TrainSpec, saved_spec

    unknown = sorted(set(config["spec"]) - {f.name for f in fields(TrainSpec)})
    if unknown:
        raise SystemExit(f"config.json names options this version lacks: {unknown}")
    return replace(saved_spec(config), out=str(out), progress=False)


def _train(spec) -> None:
    from agents.train import train

    train(spec)


def _first_index(events: list[dict], kind: str) -> int | None:
    return next((i for i, e in enumerate(events) if e.get("event") == kind), None)


def rerun_until(run: Path, work: Path, until: str = "feedback", poll: float = 2.0) -> list[dict]:
    """Train ``run``'s stored command into ``work`` and stop at its first ``until`` event.

    Returns:
        The rerun's events (without ``time``) up to and including that event; all of them if
        the run ended first.
    """
    config = json.loads((run / "config.json").read_text())
    spec = _spec_from_config(config, work)
    metrics = work / "metrics.jsonl"
    if metrics.exists():  # an earlier rerun's events would be read before train() clears them
        metrics.unlink()
    proc = mp.get_context("spawn").Process(target=_train, args=(spec,), daemon=True)
    proc.start()
    try:
        while proc.is_alive():
            time.sleep(poll)
            if metrics.exists():
                events = load_events(metrics, running=True)
                if _first_index(events, until) is not None:
                    break
    finally:
        if proc.is_alive():
            proc.terminate()
        proc.join()
    events = load_events(metrics, running=True) if metrics.exists() else []
    k = _first_index(events, until)
    return events if k is None else events[: k + 1]


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("runs", nargs="+", help="stored run folders with config.json and metrics.jsonl")
    p.add_argument("--until", default="feedback",
                   help="stop each rerun at the first event of this kind (feedback)")  # fmt: skip
    p.add_argument("--work", default="runs/rerun_match", help="folder for the reruns")
    p.add_argument("--out", default=None, help="JSON file for the results")
    args = p.parse_args(argv)
    needed = ("config.json", "metrics.jsonl")
    missing = [r for r in args.runs if not all((Path(r) / f).exists() for f in needed)]
    if missing:
        p.error(f"expected run folders with config.json and metrics.jsonl; missing in {missing}")
    results = {}
    for run in map(Path, args.runs):
        work = Path(args.work) / run.name
        new = rerun_until(run, work, args.until)
        if _first_index(new, args.until) is None:
            p.error(f"{run}: the rerun logged no {args.until!r} event ({len(new)} events)")
        r = results[str(run)] = compare_events(new, load_events(run / "metrics.jsonl"))
        if r["repeats"]:
            print(f"{run}: repeats all {r['compared']} events up to the first {args.until!r}",
                  flush=True)  # fmt: skip
        else:
            d = r["departs"]
            figs = ", ".join(f"{k} {a} (stored {b})" for k, (a, b) in d["figures"].items())
            print(f"{run}: departs at event {d['index']} ({d['event']}, step {d['step']}): "
                  f"{figs}", flush=True)  # fmt: skip
    if args.out:
        os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
        with open(args.out, "w", encoding="utf-8") as f:
            json.dump({"until": args.until, "runs": results}, f, indent=1)


if __name__ == "__main__":
    main()
