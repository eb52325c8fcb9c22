"""The agent half of an offline run: gradient steps with periodic checkpoints, Ctrl-C that
stops between two steps, the final evaluation; and the resumption of a stopped run.

A run with an ``out`` folder saves ``checkpoint.pt`` every ``checkpoint_every`` steps and when
it is stopped with Ctrl-C (the first SIGINT is deferred to the next step boundary, so the
checkpoint is whole; a second stops at once). Such a checkpoint holds, beside the policy and
critics of :meth:`~agents.offline.agent.OfflineAgent.state_dict`, a ``"resume"`` entry: the
target networks, optimiser moments and batch generator states, the (scaled) rewards the agent
learns from, the summary so far and how many bytes of ``metrics.jsonl`` it accounts for.
:func:`resume_offline` (``pbrl-gym train-offline --resume DIR``) continues from it, and the run
it finishes is the one an unstopped run would have finished. The reward model is not fitted
again: its rewards are in the checkpoint. The final checkpoint holds no ``"resume"`` entry.
"""

from __future__ import annotations

import hashlib
import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from agents.common.interrupt import DeferredInterrupt, StopRequested, stop_point
from agents.evaluation import evaluate
from agents.offline.agent import OfflineAgent, OfflineConfig
from agents.offline.data import OfflineDataset, load_dataset
from pbrl_gym._files import replaced, save_atomic
from pbrl_gym.errors import ConfigError

__all__ = ["CHECKPOINT", "AgentPhase", "dataset_fingerprint", "resume_offline", "run_agent"]

CHECKPOINT = "checkpoint.pt"
"""The run folder's checkpoint: mid-run (with a ``"resume"`` entry) or final."""


def dataset_fingerprint(dataset: OfflineDataset) -> str:
    """SHA-256 of the dataset's episode layout and transition arrays: a resumed run must learn
    from the same transitions as the run it continues."""
    h = hashlib.sha256()
    for a in (dataset.episode_lengths, dataset.observations, dataset.next_observations,
              dataset.actions, dataset.rewards, dataset.terminations,
              dataset.truncations):  # fmt: skip
        h.update(memoryview(np.ascontiguousarray(a)).cast("B"))
    return h.hexdigest()


@dataclass
class AgentPhase:
    """The agent half of one run, as :func:`run_agent` carries it out.

    Attributes:
        dataset: The transitions (and the env to evaluate in).
        agent: The agent, at ``agent.num_updates`` steps (0 for a new run).
        steps: Gradient steps of the whole run.
        out: Run folder, or None to write nothing.
        summary: Results so far (the reward model's, for a preference run).
        log_every: Steps between ``metrics.jsonl`` rows.
        checkpoint_every: Steps between checkpoints (0: only when stopped and at the end).
        eval_episodes: Final evaluation episodes.
        fingerprint: :func:`dataset_fingerprint` of ``dataset``.
        metrics_bytes: Bytes of ``metrics.jsonl`` written by the steps done so far.
        spent: ``{"agent_s", "total_s"}`` seconds spent before this start.
    """

    dataset: OfflineDataset
    agent: OfflineAgent
    steps: int
    out: Path | None
    summary: dict[str, float]
    log_every: int
    checkpoint_every: int
    eval_episodes: int
    fingerprint: str
    metrics_bytes: int = 0
    spent: dict[str, float] = field(default_factory=lambda: {"agent_s": 0.0, "total_s": 0.0})


def _save_progress(phase: AgentPhase, metrics_bytes: int, agent_s: float, total_s: float) -> None:
    """Save a checkpoint that :func:`resume_offline` continues from."""
    agent = phase.agent
    resume = {
        "training": agent.training_state(),
        "rewards": agent.data["reward"].cpu().numpy(),
        "summary": dict(phase.summary),
        "metrics_bytes": metrics_bytes,
        "spent": {"agent_s": agent_s, "total_s": total_s},
        "fingerprint": phase.fingerprint,
        "torch_rng": torch.get_rng_state(),
    }
    assert phase.out is not None
    save_atomic(agent.state_dict() | {"resume": resume}, phase.out / CHECKPOINT)


def run_agent(phase: AgentPhase, progress: Any = None, t0: float | None = None) -> dict[str, float]:
    """Train ``phase.agent`` to ``phase.steps`` steps, evaluate it, and (with ``phase.out``)
    write ``metrics.jsonl``, ``checkpoint.pt`` and ``eval.json``; returns the summary.

    Raises:
        StopRequested: Ctrl-C; with ``phase.out`` a checkpoint of the last whole step is saved
            first.
    """
    t0 = time.perf_counter() if t0 is None else t0
    agent, out, summary = phase.agent, phase.out, dict(phase.summary)
    log = None
    if out is not None:
        log = open(out / "metrics.jsonl", "r+b" if phase.metrics_bytes else "wb")
        log.truncate(phase.metrics_bytes)  # rows after the checkpoint are written again
        log.seek(phase.metrics_bytes)
    t1 = time.perf_counter()

    def agent_s() -> float:
        return phase.spent["agent_s"] + time.perf_counter() - t1

    def save() -> None:
        if out is not None and log is not None:
            log.flush()
            os.fsync(log.fileno())  # the checkpoint below records how far the file got
            total = phase.spent["total_s"] + time.perf_counter() - t0
            _save_progress(phase, log.tell(), agent_s(), total)

    message = ("stopping after the current gradient step; press Ctrl-C again to stop at once "
               "without saving")  # fmt: skip
    try:
        with DeferredInterrupt(message):
            try:
                for step in range(agent.num_updates + 1, phase.steps + 1):
                    stop_point()
                    info = agent.update()
                    if log is not None and (step % phase.log_every == 0 or step == phase.steps):
                        log.write((json.dumps({"step": step, **info}) + "\n").encode())
                    if progress is not None:
                        progress.update(1)
                    every = phase.checkpoint_every
                    if every and step % every == 0 and step < phase.steps:
                        save()
                stop_point()
                save()  # a stop during the final evaluation loses no training
                stop_point()  # a stop asked during that save
            except StopRequested:
                save()
                raise
    finally:
        if log is not None:
            log.close()
    summary["time/agent_s"] = agent_s()
    if phase.eval_episodes > 0:
        ds = phase.dataset
        assert ds.make_env is not None
        env = ds.make_env()
        res = evaluate(agent, env, episodes=phase.eval_episodes, seed=10_000)
        env.close()
        summary |= {k: v for k, v in res.summary().items() if k.startswith("eval/")}
        norm = ds.normalized_score(np.asarray(res.returns_true))
        if norm is not None:
            summary["eval/normalized_score"] = float(norm.mean())
            summary["eval/normalized_score_std"] = float(norm.std())
    summary["time/total_s"] = phase.spent["total_s"] + time.perf_counter() - t0
    if out is not None:  # eval.json first: until it exists the checkpoint still resumes
        with replaced(out / "eval.json") as tmp, open(tmp, "w", encoding="utf-8") as f:
            json.dump(summary, f, indent=2)
        save_atomic(agent.state_dict(), out / CHECKPOINT)
    return summary


def _refuse(out: Path, why: str) -> ConfigError:
    return ConfigError(f"resume_offline out={str(out)!r}: {why}")


def resume_offline(
    out: str | os.PathLike[str],
    dataset: str | os.PathLike[str] | OfflineDataset | None = None,
    device: str | torch.device | None = None,
    progress: Any = None,
) -> dict[str, float]:
    """Continue the offline run in ``out`` from its checkpoint, with the settings it started
    with (its ``config.json``), and finish it as :func:`~agents.offline.train.train_offline`.

    Args:
        out: The run folder.
        dataset: The dataset (default: the id or path the run was started on, as recorded in
            ``config.json``; a run on :func:`~agents.offline.data.from_arrays` data needs it
            given again). It must hold the same transitions.
        device: Torch device of the agent's networks (default: the run's, from ``config.json``;
            a run moves between devices freely).
        progress: Optional object with ``update(n)``, advanced per agent step.

    Returns:
        The summary of the finished run (as ``train_offline`` returns it).

    Raises:
        ConfigError: ``out`` holds no offline run, a finished one, one stopped before its first
            checkpoint, or ``dataset`` is not the run's.
    """
    t0 = time.perf_counter()
    folder = Path(out)
    try:
        config = json.loads((folder / "config.json").read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise _refuse(folder, "expected the folder of an offline run, with its config.json; "
                      "there is none (the folder of a run stopped before its agent's first "
                      "step holds none either: start that run again with overwrite=True, "
                      "--overwrite).") from None  # fmt: skip
    if (folder / "eval.json").exists():
        raise _refuse(folder, "the run finished (eval.json is there); nothing to resume.")
    path = folder / CHECKPOINT
    state = torch.load(path, map_location="cpu", weights_only=False) if path.exists() else {}
    if "resume" not in state:
        raise _refuse(folder, "the run stopped before its first checkpoint (every "
                      f"{config['checkpoint_every']} steps); start it again with "
                      "overwrite=True (--overwrite).")  # fmt: skip
    resume = state["resume"]
    metrics = folder / "metrics.jsonl"
    if (metrics.stat().st_size if metrics.exists() else 0) < resume["metrics_bytes"]:
        raise _refuse(folder, f"metrics.jsonl is shorter than the {resume['metrics_bytes']} bytes "
                      "its checkpoint records (a file cut or replaced since); restore it, or "
                      "start the run again with overwrite=True (--overwrite).")  # fmt: skip
    source = dataset if dataset is not None else config.get("dataset_source")
    if source is None:
        raise _refuse(folder, f"the run was trained on in-memory data ({config['dataset']!r}); "
                      "pass the same dataset as dataset=.")  # fmt: skip
    ds = load_dataset(source)
    if dataset_fingerprint(ds) != resume["fingerprint"]:
        raise _refuse(folder, f"dataset {ds.dataset_id!r} ({ds.num_transitions} transitions) "
                      f"is not the one the run learns from ({config['dataset']!r}, "
                      f"{config['num_transitions']} transitions); expected the same "
                      "data.")  # fmt: skip
    cfg = OfflineConfig.from_dict(config["agent_config"])
    device = config.get("device", "cpu") if device is None else device
    agent = OfflineAgent(ds, state["kind"], cfg, resume["rewards"], seed=config["seed"],
                         device=device)  # fmt: skip
    agent.load_state(state, resume["training"])
    torch.set_rng_state(resume["torch_rng"])
    if progress is not None:
        progress.update(agent.num_updates)
    phase = AgentPhase(
        ds, agent, config["steps"], folder, resume["summary"], config["log_every"],
        config["checkpoint_every"], config["eval_episodes"], resume["fingerprint"],
        resume["metrics_bytes"], resume["spent"],
    )  # fmt: skip
    return run_agent(phase, progress, t0)
