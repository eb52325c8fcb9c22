"""``pbrl-gym train-offline`` and ``pbrl-gym collect``: argument parsing and the two commands.

The flags of :class:`~agents.offline.agent.OfflineConfig`'s scalar fields (and STAR's ``beta``
and ``eta``) and of the reward model's :class:`~pbrl_gym.PreferenceConfig` fields
(:data:`REWARD_FIELDS`) are generated from the dataclasses, with their field docstrings as help.

Example:
    >>> import argparse
    >>> p = argparse.ArgumentParser()
    >>> add_train_arguments(p)
    >>> args = p.parse_args(["--dataset", "mujoco/hopper/medium-v0", "--steps", "10"])
    >>> args.algo, args.labels, args.steps, args.segment_length
    ('star', 'scripted', 10, 100)
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import typing
from pathlib import Path
from typing import Any

from agents.conservative import STARConfig
from agents.offline.agent import OfflineConfig
from pbrl_gym.config import PreferenceConfig
from pbrl_gym.errors import ConfigError

__all__ = [
    "REWARD_FIELDS", "add_train_arguments", "run_train", "add_collect_arguments", "run_collect",
]  # fmt: skip

_STAR_FIELDS = ("beta", "eta")
REWARD_FIELDS = (
    "ensemble_size", "reward_hidden_sizes", "margin", "reward_lr", "reward_batch_size",
    "reward_updates", "early_stop_accuracy", "normalize_inputs", "action_inputs",
)  # fmt: skip
"""The :class:`~pbrl_gym.PreferenceConfig` fields that ``train-offline`` takes as flags (those
of the reward ensemble; unset ones keep PreferenceConfig's defaults)."""


def _config_fields(cls: type) -> list[tuple[dataclasses.Field, type]]:
    hints = typing.get_type_hints(cls)
    return [
        (f, hints[f.name]) for f in dataclasses.fields(cls) if hints[f.name] in (int, float, bool)
    ]


def add_train_arguments(parser: argparse.ArgumentParser) -> None:
    """Flags of ``train-offline`` (see :func:`agents.offline.train.train_offline`)."""
    from agents.offline.train import ALGOS
    from pbrl_gym.cli import _add_dataclass_arguments, _field_docs

    parser.add_argument(
        "--dataset",
        default=None,
        metavar="MINARI_ID_OR_PATH",
        help="local Minari dataset id (under MINARI_DATASETS_PATH) or folder (required, except "
        "with --resume, where it names where the run's dataset is now)",
    )
    parser.add_argument(
        "--resume",
        default=None,
        metavar="DIR",
        help="continue the stopped run in DIR from its checkpoint, with the settings it started "
        "with (only --dataset, --device and --progress may be given with it)",
    )
    parser.add_argument(
        "--checkpoint-every",
        type=int,
        default=10_000,
        help="agent steps between checkpoints that --resume continues from; 0: only when "
        "stopped with Ctrl-C (%(default)s)",
    )
    parser.add_argument(
        "--algo",
        default="star",
        choices=sorted(ALGOS),
        help="star / mr (IQL on a Bradley-Terry reward) from labels; iql / "
        "td3bc on the true reward; bc (%(default)s)",
    )
    parser.add_argument(
        "--labels",
        default="scripted",
        metavar="scripted|FILE",
        help="'scripted' (B-Pref rational teacher on the dataset rewards), the labels.jsonl "
        "of an offline run (docs/offline.md gives its format) or a Preference Transformer label "
        "folder (%(default)s)",
    )
    parser.add_argument(
        "--feedback",
        type=int,
        default=None,
        help="scripted pairs (default 100), or the most pairs read from FILE (default: all)",
    )
    parser.add_argument(
        "--segment-length", type=int, default=100, help="steps per segment (%(default)s)"
    )
    parser.add_argument(
        "--steps", type=int, default=100_000, help="agent gradient steps (%(default)s)"
    )
    parser.add_argument("--seed", type=int, default=0, help="seed (%(default)s)")
    parser.add_argument(
        "--eval-episodes", type=int, default=10, help="final evaluation episodes (%(default)s)"
    )
    parser.add_argument("--out", default=None, metavar="DIR",
                        help="output folder (default runs/offline-ALGO-DATASET-sSEED)")  # fmt: skip
    parser.add_argument("--overwrite", action="store_true",
                        help="replace an earlier run in --out (without it a used folder is "
                             "refused)")  # fmt: skip
    parser.add_argument(
        "--device",
        default=None,
        help="torch device of the agent's networks, e.g. cuda (default: cpu; with --resume, the "
        "run's own)",
    )
    parser.add_argument(
        "--progress",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="show a progress bar of the agent's steps (%(default)s)",
    )
    docs = _field_docs(OfflineConfig)
    for f, typ in _config_fields(OfflineConfig):
        flag = "--" + f.name.replace("_", "-")
        text = docs.get(f.name, "").replace("%", "%%")
        if typ is bool:
            parser.add_argument(flag, action=argparse.BooleanOptionalAction, default=f.default,
                                help=text)  # fmt: skip
        else:
            parser.add_argument(flag, type=typ, default=f.default, help=text + " (%(default)s)")
    star_docs = _field_docs(STARConfig)
    for name in _STAR_FIELDS:
        default = getattr(STARConfig(), name)
        parser.add_argument(f"--{name}", type=float, default=default,
                            help=star_docs.get(name, "") + " (%(default)s)")  # fmt: skip
    group = parser.add_argument_group("reward model settings (pbrl_gym.PreferenceConfig; star, mr)")
    skip = tuple(n for n in PreferenceConfig.field_names() if n not in REWARD_FIELDS)
    _add_dataclass_arguments(group, PreferenceConfig, skip=skip, unset_defaults=True)


def reward_config(args: argparse.Namespace) -> PreferenceConfig | None:
    """The reward model settings given as flags, or None when none was.

    Raises:
        ConfigError: A reward flag with an algorithm that trains no reward model, or
            ``--margin`` with ``mr`` (margin 0 by definition).
    """
    given = {n: getattr(args, n) for n in REWARD_FIELDS if getattr(args, n) is not None}
    if not given:
        return None
    flags = ", ".join("--" + n.replace("_", "-") for n in given)
    if args.algo not in ("star", "mr"):
        raise ConfigError(
            f"train-offline --algo {args.algo}: {flags} set the reward model, which only star "
            "and mr train; expected no reward flags for it"
        )
    if args.algo == "mr" and "margin" in given:
        raise ConfigError(
            f"train-offline --algo mr --margin {given['margin']}: mr is IQL on a plain "
            "Bradley-Terry reward (margin 0); use --algo star for another margin"
        )
    if "reward_hidden_sizes" in given:
        given["reward_hidden_sizes"] = tuple(given["reward_hidden_sizes"])
    return PreferenceConfig(**given)


_RESUME_FLAGS = ("resume", "dataset", "device", "progress")
"""The ``train-offline`` flags that may go with ``--resume``."""


def _given_with_resume(args: argparse.Namespace) -> list[str]:
    """The flags other than :data:`_RESUME_FLAGS` given a value other than their default."""
    parser = argparse.ArgumentParser()
    add_train_arguments(parser)
    defaults = vars(parser.parse_args([]))
    return ["--" + k.replace("_", "-") for k, v in vars(args).items()
            if k in defaults and k not in _RESUME_FLAGS and v != defaults[k]]  # fmt: skip


def run_train(args: argparse.Namespace) -> int:
    """Run ``train-offline`` with parsed ``args``; prints the final evaluation."""
    if args.resume is not None:
        given = _given_with_resume(args)
        if given:
            raise ConfigError(
                f"train-offline --resume {args.resume} continues the run with the settings it "
                f"started with; expected no {', '.join(given)} (only --dataset, --device, "
                "--progress)"
            )
        out, saved = args.resume, _saved_config(args.resume)
        algo, labels, feedback = saved.get("algo"), saved.get("labels"), saved.get("feedback")
        steps, name = saved.get("steps"), saved.get("dataset", "")

        def run(bar: Any) -> dict[str, float]:
            from agents.offline.loop import resume_offline

            return resume_offline(out, dataset=args.dataset, device=args.device, progress=bar)
    else:
        if args.dataset is None:
            raise ConfigError(
                "train-offline: expected --dataset MINARI_ID_OR_PATH (or --resume DIR)"
            )
        values = {f.name: getattr(args, f.name) for f, _ in _config_fields(OfflineConfig)}
        star = dataclasses.replace(STARConfig(), **{n: getattr(args, n) for n in _STAR_FIELDS})
        cfg = OfflineConfig(star=star, **values)
        rcfg = reward_config(args)
        out = args.out or (
            f"runs/offline-{args.algo}-{args.dataset.replace('/', '_')}-s{args.seed}"
        )
        algo, labels, feedback = args.algo, args.labels, args.feedback
        steps, name = args.steps, args.dataset

        def run(bar: Any) -> dict[str, float]:
            return _train(args, out, cfg, rcfg, bar)

    bar = None
    if args.progress:
        from tqdm import tqdm

        bar = tqdm(total=steps, desc=f"{algo} {name}", unit="step", mininterval=0.5,
                   file=sys.stderr)  # fmt: skip
    try:
        summary = run(bar)
    except KeyboardInterrupt:
        print(f"\nstopped. {_how_to_go_on(out)}", file=sys.stderr)
        return 130
    finally:
        if bar is not None:
            bar.close()
    used, held = summary.get("reward/pairs"), summary.get("reward/pairs_held")
    if used is not None and held is not None and used < held and labels != "scripted":
        print(f"trained on the first {used:.0f} of the {held:.0f} labelled pairs of "
              f"{labels} (--feedback {feedback})")  # fmt: skip
    print("final evaluation (true reward):\n  " + "\n  ".join(
        f"{k} = {v:.4g}" for k, v in summary.items()))  # fmt: skip
    print(
        f"outputs in {out}/: config.json, metrics.jsonl, checkpoint.pt, eval.json"
        + (", prefs.sqlite, labels.jsonl" if algo in ("star", "mr") else "")
    )
    return 0


def _saved_config(out: str) -> dict[str, Any]:
    """The run's ``config.json`` (empty when there is none: ``resume_offline`` says why)."""
    path = Path(out) / "config.json"
    return json.loads(path.read_text(encoding="utf-8")) if path.exists() else {}


def _how_to_go_on(out: str) -> str:
    """What a stopped run's folder allows: resuming from its checkpoint, or starting again."""
    path = Path(out) / "checkpoint.pt"
    if path.exists() and (Path(out) / "config.json").exists():
        import torch

        state = torch.load(path, map_location="cpu", weights_only=False)
        if "resume" in state:
            return (f"{out} holds a checkpoint at step {state.get('num_updates')}; `pbrl-gym "
                    f"train-offline --resume {out}` continues the run from there.")  # fmt: skip
    return (f"{out} holds no checkpoint yet; run the command again with --overwrite to start "
            "over.")  # fmt: skip


def _train(args: argparse.Namespace, out: str, cfg: OfflineConfig, rcfg: PreferenceConfig | None,
           bar: object) -> dict[str, float]:  # fmt: skip
    from agents.offline.train import train_offline

    return train_offline(
        args.dataset, algo=args.algo, labels=args.labels, feedback=args.feedback,
        steps=args.steps, seed=args.seed, out=out, segment_length=args.segment_length,
        agent_config=cfg, reward_config=rcfg, eval_episodes=args.eval_episodes,
        overwrite=args.overwrite, device=args.device or "cpu", progress=bar,
        checkpoint_every=args.checkpoint_every,
    )  # fmt: skip


def add_collect_arguments(parser: argparse.ArgumentParser) -> None:
    """Flags of ``collect`` (see :func:`agents.offline.collect.collect`)."""
    parser.add_argument(
        "--checkpoint",
        required=True,
        metavar="RUN_DIR/checkpoint.pt",
        help="agent checkpoint written by pbrl-gym train",
    )
    parser.add_argument("--episodes", type=int, required=True, help="episodes to record")
    parser.add_argument(
        "--noise",
        type=float,
        default=0.0,
        help="Gaussian action noise std, in half action ranges (%(default)s)",
    )
    parser.add_argument(
        "--out",
        required=True,
        metavar="DATASET_ID",
        help="Minari id written under MINARI_DATASETS_PATH, e.g. pbrl/pendulum/medium-v0",
    )
    parser.add_argument("--seed", type=int, default=0, help="reset and noise seed (%(default)s)")
    parser.add_argument(
        "--ref-min-score",
        type=float,
        default=None,
        help="reference random-policy return recorded for normalised scores",
    )
    parser.add_argument("--ref-max-score", type=float, default=None,
                        help="reference expert return recorded for normalised scores")  # fmt: skip


def run_collect(args: argparse.Namespace) -> int:
    """Run ``collect`` with parsed ``args``; prints the dataset's size and mean return."""
    import numpy as np

    from agents.offline.collect import collect

    ds = collect(args.checkpoint, args.out, args.episodes, args.noise, args.seed,
                 args.ref_min_score, args.ref_max_score)  # fmt: skip
    returns = [float(np.sum(ep.rewards)) for ep in ds.iterate_episodes()]
    summary = {"dataset": args.out, "episodes": ds.total_episodes, "steps": ds.total_steps}
    print(json.dumps(summary | {"mean_return": float(np.mean(returns))}))
    return 0
