"""PNG charts of a sweep report: learning curves with interval bands, and the aggregate scores.

Example:
    >>> from pbrl_gym.sweep.report import gather
    >>> learning_curves(gather("runs/sweep"), "curves.png")  # doctest: +SKIP
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["learning_curves", "score_chart"]


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def learning_curves(table: Any, path: str, seed: int = 0, reps: int = 2000) -> None:
    """One panel per task: each method's mean evaluation score over seeds against env steps,
    with a bootstrap 95% band over seeds (rliable's interval estimates; a band needs two seeds).

    Args:
        table: :func:`pbrl_gym.sweep.report.gather` output.
        path: PNG file to write.
    """
    from rliable import metrics

    from pbrl_gym.sweep.report import bootstrap

    plt = _pyplot()
    tasks = sorted(set(table["task"]))
    cols = min(3, len(tasks))
    rows = (len(tasks) + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.2 * rows), squeeze=False)
    for ax, task in zip(axes.flat, tasks, strict=False):
        part = table[table["task"] == task]
        for method in sorted(set(part["method"])):
            wide = part[part["method"] == method].pivot_table(
                index="seed", columns="step", values="score"
            )
            wide = wide.dropna(axis=1)  # steps every seed has reached
            if wide.shape[1] == 0:
                continue
            steps = wide.columns.to_numpy()
            scores = wide.to_numpy()  # (seeds, steps)
            mean = scores.mean(axis=0)
            (line,) = ax.plot(steps, mean, label=f"{method} ({scores.shape[0]})")
            if scores.shape[0] > 1:
                per_step = {str(j): scores[:, j : j + 1] for j in range(len(steps))}
                _, ci = bootstrap(
                    per_step, lambda x: np.array([metrics.aggregate_mean(x)]), seed, reps
                )
                low = [ci[str(j)][0, 0] for j in range(len(steps))]
                high = [ci[str(j)][1, 0] for j in range(len(steps))]
                ax.fill_between(steps, low, high, color=line.get_color(), alpha=0.2)
        ax.set_title(task, fontsize=9)
        ax.set_xlabel("env steps")
        metaworld = part["success_rate"].notna().any()
        ax.set_ylabel("success rate" if metaworld else "return")
        ax.legend(fontsize=7)
    for ax in list(axes.flat)[len(tasks) :]:
        ax.axis("off")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def score_chart(scores: list[dict[str, Any]], path: str, group: str = "all") -> bool:
    """rliable's interval chart of the IQM and mean normalised scores of ``group``.

    Args:
        scores: :func:`pbrl_gym.sweep.report.aggregate` output.
        path: PNG file to write.

    Returns:
        False (and no file) when ``scores`` holds nothing for ``group``.
    """
    from rliable import plot_utils

    rows = [r for r in scores if r["group"] == group]
    if not rows:
        return False
    plt = _pyplot()
    methods = list(dict.fromkeys(r["method"] for r in rows))
    est, ci = {}, {}
    for m in methods:
        mine = {r["metric"]: r for r in rows if r["method"] == m}
        est[m] = np.array([mine["iqm"]["estimate"], mine["mean"]["estimate"]])
        ci[m] = np.array(
            [[mine["iqm"]["ci_low"], mine["mean"]["ci_low"]],
             [mine["iqm"]["ci_high"], mine["mean"]["ci_high"]]], float
        )  # fmt: skip
        ci[m] = np.where(np.isnan(ci[m]), est[m], ci[m])  # no interval (1 run): a point
    fig, _ = plot_utils.plot_interval_estimates(
        est, ci, metric_names=["IQM", "Mean"], algorithms=methods,
        xlabel="normalised score (method / baseline)",
    )  # fmt: skip
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return True
