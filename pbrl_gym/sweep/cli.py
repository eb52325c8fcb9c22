"""``pbrl-gym sweep FILE --out DIR`` and ``pbrl-gym report DIR``.

Example:
    >>> import argparse
    >>> p = argparse.ArgumentParser()
    >>> add_sweep_arguments(p)
    >>> p.parse_args(["examples/sweep.toml", "--out", "runs/x"]).max_parallel is None
    True
"""

from __future__ import annotations

import argparse
import signal
import sys

from pbrl_gym.errors import ConfigError, PbRLError

__all__ = ["add_sweep_arguments", "add_report_arguments", "run_sweep_command",
           "run_report_command"]  # fmt: skip


def add_sweep_arguments(parser: argparse.ArgumentParser) -> None:
    """The ``pbrl-gym sweep`` arguments."""
    parser.add_argument("file", help="TOML or YAML (.yaml/.yml) sweep file (see docs/sweeps.md)")
    parser.add_argument("--out", required=True, help="sweep folder; starting again resumes it")
    parser.add_argument(
        "--max-parallel", type=int, default=None, metavar="N",
        help="CPUs the running trials use at once, each its `threads` flag, default 1 (default: "
             "the free cores here, the cluster's CPUs with --address)",
    )  # fmt: skip
    parser.add_argument(
        "--address", default=None, metavar="ADDR",
        help="Ray cluster address (default: start a local Ray on this machine)",
    )  # fmt: skip
    parser.add_argument("--poll", type=float, default=15.0, metavar="S",
                        help="seconds between progress lines (%(default)s)")  # fmt: skip
    parser.add_argument("--recorded", default=None, metavar="CSV",
                        help="an earlier report's results.csv: the finished trials it holds "
                             "are not run again (e.g. after moving to a new machine)")  # fmt: skip
    parser.add_argument(
        "--dry-run",
        action="store_true",
        help="print the planned trials, their status and commands (with --recorded, the trials "
        "the file holds are 'recorded'); run nothing",
    )


def add_report_arguments(parser: argparse.ArgumentParser) -> None:
    """The ``pbrl-gym report`` arguments."""
    parser.add_argument("dir", help="a sweep's --out folder")
    parser.add_argument("--baseline", default="", metavar="METHOD",
                        help="normalising method (default: the sweep file's, sac-true); "
                             "'none' for raw scores")  # fmt: skip
    parser.add_argument("--pair", action="append", default=None, metavar="X:Y",
                        help="probability of improvement of X over Y (repeatable; default: "
                             "STAR variants over PEBBLE)")  # fmt: skip
    parser.add_argument("--parquet", action="store_true", help="also write results.parquet")
    parser.add_argument("--no-plots", action="store_true", help="skip the PNG charts")
    parser.add_argument("--recorded", default=None, metavar="CSV",
                        help="an earlier report's results.csv: its trials are reported beside "
                             "the folder's")  # fmt: skip
    parser.add_argument("--reps", type=int, default=2000,
                        help="bootstrap samples of every interval (%(default)s)")  # fmt: skip


def _raise_interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt


def _stop_on_signals() -> None:
    """SIGINT and SIGTERM stop the sweep cleanly (trials save checkpoints), also when it was
    started in the background, where a shell leaves SIGINT ignored."""
    signal.signal(signal.SIGINT, _raise_interrupt)
    signal.signal(signal.SIGTERM, _raise_interrupt)


def run_sweep_command(args: argparse.Namespace) -> int:
    """Run ``pbrl-gym sweep``; exit status 1 when a trial failed, 2 on a bad sweep file."""
    from pbrl_gym.sweep.runner import run_sweep
    from pbrl_gym.sweep.spec import load_sweep

    _stop_on_signals()
    try:
        if args.max_parallel is not None and args.max_parallel < 1:
            raise ConfigError(f"--max-parallel {args.max_parallel}: expected at least 1.")
        spec = load_sweep(args.file)
        if args.dry_run:
            return _dry_run(spec, args.out, args.recorded)
        result = run_sweep(spec, args.out, max_parallel=args.max_parallel,
                           address=args.address, poll_s=args.poll, recorded=args.recorded,
                           echo=lambda s: print(s, flush=True))  # fmt: skip
    except PbRLError as exc:
        print(f"pbrl-gym sweep: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"stopped; run the same command again to continue {args.out}", file=sys.stderr)
        return 130
    running = f", {len(result.running)} left running elsewhere" if result.running else ""
    print(f"finished {len(result.done)} trials, {len(result.skipped)} were done before, "
          f"{len(result.failed)} failed{running}; report with: pbrl-gym report "
          f"{args.out}")  # fmt: skip
    for trial, log in result.failed.items():
        print(f"  failed: {trial} ({log})")
    return 1 if result.failed else 0


def _dry_run(spec: object, out: str, recorded: str | None = None) -> int:
    """Print every planned trial (status: new, resumable, done, recorded: finished in the
    ``--recorded`` file, running: its train process is alive on this host, or changed: its
    folder holds a trial planned otherwise, which a real start refuses); write nothing.

    Raises:
        ConfigError: A recorded trial that differs from the plan, as a real start refuses it.
    """
    import shlex

    from pbrl_gym.sweep.plan import plan_changed, plan_trials
    from pbrl_gym.sweep.recorded import check_recorded, finished_trials, load_recorded
    from pbrl_gym.sweep.runner import sweep_statuses

    trials = plan_trials(spec, out)  # type: ignore[arg-type]
    kept = set()
    if recorded is not None:
        kept = check_recorded(trials, finished_trials(load_recorded(recorded)))
    statuses = sweep_statuses(trials, kept)
    counts = {s: 0 for s in ("new", "resumable", "running", "done", "recorded", "changed")}
    for t in trials:
        status = "changed" if plan_changed(t) else statuses[t.trial_id]
        counts[status] += 1
        print(f"{t.trial_id}  {status}  pbrl-gym {shlex.join(t.argv())}")
    summary = ", ".join(f"{n} {s}" for s, n in counts.items() if n)
    print(f"{len(trials)} trials ({summary}); --dry-run: nothing was run or written")
    return 2 if counts["changed"] else 0


def run_report_command(args: argparse.Namespace) -> int:
    """Run ``pbrl-gym report``; exit status 2 on a folder without trials or a bad --pair."""
    from pbrl_gym.sweep.report import report

    try:
        pairs = None
        if args.pair:
            pairs = []
            for p in args.pair:
                x, sep, y = p.partition(":")
                if not (sep and x and y):
                    raise ConfigError(f"--pair {p!r}: expected X:Y, e.g. star:pebble.")
                pairs.append((x, y))
        baseline = None if args.baseline == "none" else args.baseline
        out = report(args.dir, baseline=baseline, pairs=pairs, parquet=args.parquet,
                     plots=not args.no_plots, reps=args.reps,
                     recorded=args.recorded)  # fmt: skip
    except PbRLError as exc:
        print(f"pbrl-gym report: error: {exc}", file=sys.stderr)
        return 2
    print(out["markdown"])
    print("wrote " + ", ".join(out["files"]))
    return 0
