"""One offline run: labels, reward learning, relabelling, agent training, evaluation.

Algorithms (the columns of Table 2 of the STAR paper):

* ``"star"``: PMR reward (``margin=0.05``) from the preference labels, offline STAR agent.
* ``"mr"``: plain Bradley-Terry reward (``margin=0``) from the same labels, IQL agent.
* ``"iql"``, ``"td3bc"``: the dataset's true reward (no labels).
* ``"bc"``: behaviour cloning of the dataset (no reward).

Rewards are scaled by ``mean episode length / (max - min episode return)`` under the reward
trained on, applied alike to true and learned rewards: IQL's locomotion recipe
``1000 / (max - min)`` where every episode runs 1000 steps, kept per step for shorter ones (so
less than IQL's on data whose episodes end early; docs/offline.md says by how much).

Example:
    >>> import numpy as np
    >>> from agents.offline.data import from_arrays
    >>> ds = from_arrays(np.random.default_rng(0).normal(size=(400, 3)),
    ...                  np.zeros((400, 1)), np.arange(400.0) % 7, np.zeros(400, bool),
    ...                  np.arange(400) % 200 == 199, env="Pendulum-v1")
    >>> from agents.offline.agent import OfflineConfig
    >>> from pbrl_gym import PreferenceConfig
    >>> out = train_offline(ds, algo="star", feedback=10, steps=5, segment_length=20,
    ...                     agent_config=OfflineConfig(hidden_sizes=(16,)), eval_episodes=1,
    ...                     reward_config=PreferenceConfig(reward_hidden_sizes=(16,)))
    >>> "eval/return_true" in out
    True
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from agents.common.run_folder import replace_earlier_run
from agents.offline.agent import OfflineAgent, OfflineConfig
from agents.offline.data import OfflineDataset, load_dataset
from agents.offline.labels import (
    LabelledPairs,
    load_labels,
    open_store,
    save_jsonl,
    scripted_pairs,
    store_pairs,
)
from agents.offline.loop import AgentPhase, dataset_fingerprint, run_agent
from agents.offline.reward import fit_reward, relabel
from pbrl_gym._files import replaced
from pbrl_gym.config import PreferenceConfig
from pbrl_gym.errors import ConfigError
from pbrl_gym.teachers import ScriptedTeacher, Teacher

__all__ = ["ALGOS", "train_offline", "reward_scale"]

ALGOS = {"star": "star", "mr": "iql", "iql": "iql", "td3bc": "td3bc", "bc": "bc"}
"""Algorithm name -> agent kind."""
_PREFERENCE_ALGOS = ("star", "mr")


def reward_scale(dataset: OfflineDataset, rewards: np.ndarray) -> float:
    """``mean episode length / (max - min)`` of the episode returns under ``rewards`` (1 if
    all returns are equal)."""
    returns = dataset.episode_returns(rewards)
    span = float(returns.max() - returns.min())
    return float(dataset.episode_lengths.mean()) / span if span > 1e-8 else 1.0


SCRIPTED_PAIRS = 100
"""Scripted pairs drawn when ``feedback`` is None."""


def _labels(
    dataset: OfflineDataset,
    labels: str | os.PathLike[str] | LabelledPairs,
    feedback: int | None,
    segment_length: int,
    teacher: Teacher | None,
    seed: int,
) -> tuple[LabelledPairs, int]:
    """The labelled pairs to train on and how many the source held."""
    if isinstance(labels, LabelledPairs):
        return labels, len(labels)
    if str(labels) == "scripted":
        n = SCRIPTED_PAIRS if feedback is None else feedback
        teacher = teacher or ScriptedTeacher(seed=seed)
        pairs = scripted_pairs(dataset, n, teacher, segment_length, seed)
        return pairs, len(pairs)
    pairs = load_labels(labels, dataset, segment_length)
    held = len(pairs)
    if feedback and held > feedback:  # the first `feedback` pairs of the file
        keep = slice(0, feedback)
        pairs = replace(
            pairs, starts0=pairs.starts0[keep], starts1=pairs.starts1[keep],
            labels=pairs.labels[keep],
        )  # fmt: skip
    return pairs, held


def _check_labels_outside(labels: Any, outdir: Path, overwrite: bool) -> None:
    """Refuse ``--overwrite`` of the folder that holds the labels file being read: the earlier
    run's ``labels.jsonl`` would be removed with it."""
    if not overwrite or isinstance(labels, LabelledPairs) or str(labels) == "scripted":
        return
    source, folder = Path(labels).resolve(), outdir.resolve()
    if source == folder or folder in source.parents:
        raise ConfigError(
            f"train_offline labels={str(labels)!r} lies in out={str(outdir)!r}, whose earlier "
            "run overwrite=True (--overwrite) would remove; copy the labels elsewhere first, "
            "or write the new run to another folder."
        )


#: What a run writes into its ``out`` folder.
RUN_FILES = ("config.json", "metrics.jsonl", "prefs.sqlite", "labels.jsonl", "checkpoint.pt",
             "eval.json")  # fmt: skip


def _prepare_out(outdir: Path, overwrite: bool) -> None:
    """Make ``outdir``; refuse one that is a file or holds an earlier run unless ``overwrite``,
    which removes that run's files first."""
    if outdir.exists() and not outdir.is_dir():
        raise ConfigError(f"train_offline out={str(outdir)!r}: expected a folder; it is a file.")

    def refusal(used: list[str]) -> str:
        return (f"train_offline out={str(outdir)!r} holds an earlier run ({', '.join(used)}); "
                "use another folder, or overwrite=True (--overwrite) to replace it.")  # fmt: skip

    replace_earlier_run(outdir, RUN_FILES, overwrite, refusal)
    outdir.mkdir(parents=True, exist_ok=True)


def train_offline(
    dataset: str | os.PathLike[str] | OfflineDataset,
    algo: str = "star",
    labels: str | os.PathLike[str] | LabelledPairs = "scripted",
    feedback: int | None = None,
    steps: int = 100_000,
    seed: int = 0,
    out: str | os.PathLike[str] | None = None,
    segment_length: int = 100,
    teacher: Teacher | None = None,
    reward_config: PreferenceConfig | None = None,
    agent_config: OfflineConfig | None = None,
    eval_episodes: int = 10,
    log_every: int = 1000,
    checkpoint_every: int = 10_000,
    overwrite: bool = False,
    device: str | torch.device = "cpu",
    progress: Any = None,
) -> dict[str, float]:
    """Train one offline agent and evaluate it in the dataset's env on the true reward.

    Args:
        dataset: A Minari id or path (:func:`agents.offline.data.load_minari`) or a dataset.
        algo: One of :data:`ALGOS`.
        labels: ``"scripted"`` (``teacher`` on the dataset's rewards), a ``.jsonl`` export or a
            Preference Transformer label folder, or pairs. Used by ``"star"`` and ``"mr"``.
        feedback: Scripted pairs to draw (None: 100); for a file, the most pairs read from it
            (None or 0: all; ``reward/pairs_held`` in the result says how many it holds).
        steps: Gradient steps of the agent.
        seed: Seed of labels, networks and batches; evaluation episodes use ``10_000 + i``.
        out: Folder for ``config.json``, ``metrics.jsonl``, ``prefs.sqlite``, ``labels.jsonl``,
            ``checkpoint.pt`` and ``eval.json`` (none written when None). A run stopped with
            Ctrl-C saves a checkpoint there first; :func:`~agents.offline.loop.resume_offline`
            continues it.
        segment_length: Steps per segment (the paper's human clips: 100).
        teacher: Labeller of ``"scripted"`` pairs (default: the rational B-Pref teacher).
        reward_config: Reward ensemble settings (``ensemble_size``, ``reward_hidden_sizes``,
            ``margin``, ``reward_updates``, ...); ``margin`` is forced to 0 for ``"mr"``.
        agent_config: Agent hyper-parameters.
        eval_episodes: Evaluation episodes at the end.
        log_every: Steps between metric rows.
        checkpoint_every: Steps between checkpoints that
            :func:`~agents.offline.loop.resume_offline` continues from (0: only when stopped
            with Ctrl-C, and before the final evaluation); with ``out`` only.
        overwrite: Replace an earlier run's files in ``out`` (otherwise a used folder is
            refused, so that two runs' labels and metrics never mix); refused when ``labels``
            is a file in ``out``.
        device: Torch device of the agent's networks (the reward model trains on the CPU).
        progress: Optional object with ``update(n)`` (e.g. a tqdm bar), advanced per agent
            step.

    Returns:
        ``eval/return_true`` (mean), its std, ``eval/normalized_score`` when the dataset has
        reference scores, reward-model accuracy on the labels and wall times.

    Raises:
        ConfigError: Unknown ``algo``, a count below its least value, a dataset without an env
            to evaluate in, or an ``out`` that is a file or holds an earlier run (without
            ``overwrite``).
        agents.common.interrupt.StopRequested: Ctrl-C during the agent's steps (a
            ``KeyboardInterrupt``), after the checkpoint was saved.
    """
    if algo not in ALGOS:
        raise ConfigError(f"train_offline algo={algo!r}: expected one of {sorted(ALGOS)}.")
    for name, value, least in (("steps", steps, 1), ("log_every", log_every, 1),
                               ("checkpoint_every", checkpoint_every, 0),
                               ("eval_episodes", eval_episodes, 0)):  # fmt: skip
        if not isinstance(value, int) or isinstance(value, bool) or value < least:
            raise ConfigError(f"train_offline {name}={value!r}: expected an int >= {least}.")
    t0 = time.perf_counter()
    ds = load_dataset(dataset)
    if ds.make_env is None and eval_episodes > 0:
        raise ConfigError(
            f"train_offline: dataset {ds.dataset_id!r} names no env to evaluate in; expected a "
            "Minari dataset with an env spec or from_arrays(..., env=...)."
        )
    torch.manual_seed(seed)
    cfg = agent_config or OfflineConfig()
    summary: dict[str, float] = {}
    rewards = ds.rewards
    outdir = Path(out) if out is not None else None
    rcfg = reward_config or PreferenceConfig()
    pairs = None
    if algo in _PREFERENCE_ALGOS:  # read (or drawn) before an earlier run is removed
        if outdir is not None:
            _check_labels_outside(labels, outdir, overwrite)
        pairs, held = _labels(ds, labels, feedback, segment_length, teacher, seed)
        summary["reward/pairs_held"] = float(held)
    if outdir is not None:
        _prepare_out(outdir, overwrite)
    if pairs is not None:
        if algo == "mr":
            rcfg = replace(rcfg, margin=0.0)
        if outdir is not None:
            store = open_store(outdir / "prefs.sqlite", ds, pairs.segment_length)
            store_pairs(store, ds, pairs)
            store.close()
            save_jsonl(pairs, outdir / "labels.jsonl")
        t1 = time.perf_counter()
        model, info = fit_reward(ds, pairs, rcfg, seed=seed)
        t2 = time.perf_counter()
        rewards = relabel(ds, model)
        summary |= {"reward/accuracy": info["accuracy"], "reward/pairs": float(len(pairs))}
        summary |= {"time/reward_fit_s": t2 - t1, "time/relabel_s": time.perf_counter() - t2}
        true_ret, learned_ret = ds.episode_returns(), ds.episode_returns(rewards)
        if len(true_ret) > 1:
            summary["reward/episode_return_corr"] = float(np.corrcoef(true_ret, learned_ret)[0, 1])
    scale = reward_scale(ds, rewards) if ALGOS[algo] != "bc" else 1.0
    agent = OfflineAgent(ds, ALGOS[algo], cfg, rewards * scale, seed=seed, device=device)
    fingerprint = dataset_fingerprint(ds) if outdir is not None else ""
    if outdir is not None:
        config = {
            "dataset": ds.dataset_id, "dataset_source": _source(dataset),
            "num_transitions": ds.num_transitions, "algo": algo, "labels": str(labels)
            if not isinstance(labels, LabelledPairs) else "pairs", "feedback": feedback,
            "pairs": None if pairs is None else len(pairs),
            "steps": steps, "seed": seed,
            "segment_length": segment_length if pairs is None else pairs.segment_length,
            "reward_config": asdict(rcfg),  # as the reward model was trained (mr: margin 0)
            "agent_config": cfg.to_dict(), "reward_scale": scale,
            "eval_episodes": eval_episodes, "log_every": log_every,
            "checkpoint_every": checkpoint_every, "device": str(device),
        }  # fmt: skip
        with replaced(outdir / "config.json") as tmp, open(tmp, "w", encoding="utf-8") as f:
            json.dump(config, f, indent=2, default=str)
    phase = AgentPhase(ds, agent, steps, outdir, summary, log_every, checkpoint_every,
                       eval_episodes, fingerprint)  # fmt: skip
    return run_agent(phase, progress, t0)


def _source(dataset: Any) -> str | None:
    """What :func:`~agents.offline.loop.resume_offline` reloads the dataset from: a dataset
    folder's absolute path or a Minari id (None for data in memory)."""
    if not isinstance(dataset, (str, os.PathLike)):
        return None
    return os.path.abspath(dataset) if os.path.exists(dataset) else os.fspath(dataset)
