"""Finished trials kept as rows of a report's table, so that a sweep continues on a new machine.

A sweep's raw trial folders stay on the machine that ran them. What a report needs of a
finished trial is small: its rows of ``report/results.csv`` (every evaluation, the final one
marked). Commit that file, and on another machine

    pbrl-gym sweep FILE --out DIR --recorded results.csv    # recorded trials are not run again
    pbrl-gym report DIR --recorded results.csv              # and are reported beside DIR's

A trial counts as recorded when the file holds its final evaluation (``final`` true) for the
same task, method and seed, with the env, algorithm and train flags the sweep file plans for it
(the ``flags`` column, the trial's flags as sorted JSON; a file written before that column
existed is checked on env and algorithm only). A file that holds a trial twice (two final rows,
or two rows of one evaluation step, as joining a file with a report that already held its rows
gives) is refused, so that no trial counts as two runs.

Example:
    >>> import pandas as pd
    >>> rows = pd.DataFrame([{"task": "t", "env": "Pendulum-v1", "suite": "other",
    ...                       "method": "sac-true", "algo": "sac-true", "seed": 0, "step": 100,
    ...                       "final": True, "score": -150.0, "return_true": -150.0,
    ...                       "success_rate": None}])
    >>> finished_trials(rows)
    {('t', 'sac-true', 0): ('Pendulum-v1', 'sac-true', None)}
"""

from __future__ import annotations

import json
import os
from typing import Any

from pbrl_gym.errors import ConfigError

__all__ = ["COLUMNS", "FLAGS", "flags_json", "load_recorded", "finished_trials", "check_recorded"]

COLUMNS = ("task", "env", "suite", "method", "algo", "seed", "step", "final", "score",
           "return_true", "success_rate")  # fmt: skip
"""The columns of :func:`pbrl_gym.sweep.report.gather`'s table, which a recorded file holds."""

FLAGS = "flags"
"""The column of a trial's train flags (:func:`flags_json`); optional in a recorded file."""


def flags_json(flags: dict[str, Any]) -> str:
    """A trial's train flags as the text of the :data:`FLAGS` column (sorted JSON)."""
    return json.dumps(flags, sort_keys=True)


def load_recorded(path: str | os.PathLike[str]) -> Any:
    """The rows of a ``results.csv`` written by ``pbrl-gym report``, as a ``pandas.DataFrame``.

    Raises:
        ConfigError: A missing file, one without the report table's columns, or one that holds
            a trial twice: more than one final row per (task, method, seed), or more than one
            row per (task, method, seed, step).
    """
    import pandas as pd

    if not os.path.isfile(path):
        raise ConfigError(f"--recorded {os.fspath(path)!r}: no such file; expected the "
                          "results.csv that pbrl-gym report wrote for the sweep.")  # fmt: skip
    table = pd.read_csv(path)
    missing = [c for c in COLUMNS if c not in table.columns]
    if missing:
        raise ConfigError(
            f"--recorded {os.fspath(path)!r}: expected the columns of pbrl-gym report's "
            f"results.csv ({', '.join(COLUMNS)}); missing {', '.join(missing)}."
        )
    table["final"] = table["final"].astype(str).str.lower().isin(("true", "1"))
    table["seed"] = table["seed"].astype(int)
    if FLAGS not in table.columns:
        table[FLAGS] = None
    table[FLAGS] = table[FLAGS].astype(object).where(table[FLAGS].notna(), None)
    _refuse_duplicates(os.fspath(path), table)
    return table[[*COLUMNS, FLAGS]]


def _refuse_duplicates(path: str, table: Any) -> None:
    key = ["task", "method", "seed"]
    finals = table[table["final"]].groupby(key).size()
    for (task, method, seed), n in finals[finals > 1].items():
        raise ConfigError(
            f"--recorded {path!r}: trial {task}/{method}/seed-{seed} has {n} final rows; "
            "expected one per trial (a file joined with another that already held this trial, "
            "or given twice?). Keep one copy of the trial's rows."
        )
    steps = table.groupby([*key, "step"]).size()
    for (task, method, seed, step), n in steps[steps > 1].items():
        raise ConfigError(
            f"--recorded {path!r}: trial {task}/{method}/seed-{seed} has {n} rows at step "
            f"{step}; expected one row per evaluation (a file joined with another that already "
            "held this trial?). Keep one copy of the trial's rows."
        )


def finished_trials(table: Any) -> dict[tuple[str, str, int], tuple[str, str, str | None]]:
    """``(task, method, seed) -> (env, algo, flags)`` of every trial with a final row in
    ``table`` (``flags`` None where the table has no :data:`FLAGS` column)."""
    final = table[table["final"].astype(bool)]
    flags = final[FLAGS] if FLAGS in final.columns else [None] * len(final)
    return {(str(r.task), str(r.method), int(r.seed)): (str(r.env), str(r.algo),
            None if f is None or f != f else str(f))
            for r, f in zip(final.itertuples(), flags, strict=True)}  # fmt: skip


def check_recorded(
    trials: list[Any], recorded: dict[tuple[str, str, int], tuple[str, str, str | None]]
) -> set[str]:
    """Trial ids of ``trials`` that ``recorded`` holds as finished.

    Raises:
        ConfigError: A recorded trial whose env, algorithm or flags differ from the plan's.
    """
    ids = set()
    for t in trials:
        key = (t.task, t.method, t.seed)
        if key not in recorded:
            continue
        env, algo, flags = recorded[key]
        if (env, algo) != (t.env, t.algo):
            raise ConfigError(
                f"--recorded: trial {t.trial_id} is recorded with env and algo {(env, algo)}; "
                f"the sweep file plans {(t.env, t.algo)}. Record the same sweep, or drop the "
                "file."
            )
        planned = flags_json(dict(t.flags))
        if flags is not None and flags != planned:
            raise ConfigError(
                f"--recorded: trial {t.trial_id} is recorded with the train flags {flags}; the "
                f"sweep file plans {planned}. Record the same sweep, or drop the file."
            )
        ids.add(t.trial_id)
    return ids
