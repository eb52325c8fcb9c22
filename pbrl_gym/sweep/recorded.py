"""Finished trials kept as rows of a report's table, so that a sweep continues on a new machine.

A sweep's raw trial folders stay on the machine that ran them. What a report needs of a
finished trial is small: its rows of ``report/results.csv`` (every evaluation, the final one
marked). Commit that file, and on another machine

    pbrl-gym sweep FILE --out DIR --recorded results.csv    # recorded trials are not run again
    pbrl-gym report DIR --recorded results.csv              # and are reported beside DIR's

A trial counts as recorded when the file holds its final evaluation (``final`` true) for the
same task, method and seed, with the env and algorithm the sweep file plans for it.

Example:
    >>> import pandas as pd
    >>> rows = pd.DataFrame([{"task": "t", "env": "Pendulum-v1", "suite": "gymnasium",
    ...                       "method": "sac-true", "algo": "sac-true", "seed": 0, "step": 100,
    ...                       "final": True, "score": -150.0, "return_true": -150.0,
    ...                       "success_rate": None}])
    >>> sorted(finished_trials(rows))
    [('t', 'sac-true', 0)]
"""

from __future__ import annotations

import os
from typing import Any

from pbrl_gym.errors import ConfigError

__all__ = ["COLUMNS", "load_recorded", "finished_trials", "check_recorded"]

COLUMNS = ("task", "env", "suite", "method", "algo", "seed", "step", "final", "score",
           "return_true", "success_rate")  # fmt: skip
"""The columns of :func:`pbrl_gym.sweep.report.gather`'s table, which a recorded file holds."""


def load_recorded(path: str | os.PathLike[str]) -> Any:
    """The rows of a ``results.csv`` written by ``pbrl-gym report``, as a ``pandas.DataFrame``.

    Raises:
        ConfigError: A missing file, or one without the report table's columns.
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
    return table[list(COLUMNS)]


def finished_trials(table: Any) -> dict[tuple[str, str, int], tuple[str, str]]:
    """``(task, method, seed) -> (env, algo)`` of every trial with a final row in ``table``."""
    final = table[table["final"].astype(bool)]
    return {(str(r.task), str(r.method), int(r.seed)): (str(r.env), str(r.algo))
            for r in final.itertuples()}  # fmt: skip


def check_recorded(trials: list[Any], recorded: dict[tuple[str, str, int], tuple[str, str]]
                   ) -> set[str]:  # fmt: skip
    """Trial ids of ``trials`` that ``recorded`` holds as finished.

    Raises:
        ConfigError: A recorded trial whose env or algorithm differs from the plan's.
    """
    ids = set()
    for t in trials:
        key = (t.task, t.method, t.seed)
        if key not in recorded:
            continue
        if recorded[key] != (t.env, t.algo):
            raise ConfigError(
                f"--recorded: trial {t.trial_id} is recorded with env and algo {recorded[key]}; "
                f"the sweep file plans {(t.env, t.algo)}. Record the same sweep, or drop the "
                "file."
            )
        ids.add(t.trial_id)
    return ids
