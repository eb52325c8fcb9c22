"""The ``pbrl-gym`` command line.

* ``pbrl-gym demo``: learn a reward model from scripted preferences (:mod:`pbrl_gym.demo`).
* ``pbrl-gym train``: train an agent (STAR by default) from scripted preferences, evaluate it
  on the true reward and write config, metrics, checkpoint and a Rerun recording
  (:mod:`agents.train`). ``pbrl-gym train --resume DIR`` continues a stopped run.
* ``pbrl-gym train-offline`` / ``pbrl-gym collect``: offline runs on Minari datasets, and
  datasets from a trained agent (:mod:`agents.offline.cli`).
* ``pbrl-gym label RUN_DIR``: label a ``--teacher web`` run's queued pairs on the web page
  (:mod:`pbrl_gym.human.label_cli`).
* ``pbrl-gym sweep FILE --out DIR``: many train runs from a sweep file, on Ray; ``pbrl-gym
  report DIR``: their tidy table, rliable scores and charts (:mod:`pbrl_gym.sweep`).

Example:
    >>> main(["train", "--help"])  # doctest: +SKIP
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import os
import re
import sys
import typing
from collections.abc import Sequence

__all__ = ["main"]


def _field_docs(cls: type) -> dict[str, str]:
    """Attribute docstrings of a dataclass (the string literal after each field)."""
    tree = ast.parse(inspect.getsource(cls))
    body = tree.body[0].body  # type: ignore[attr-defined]
    docs = {}
    for prev, node in zip(body, body[1:], strict=False):
        if (
            isinstance(prev, ast.AnnAssign)
            and isinstance(prev.target, ast.Name)
            and isinstance(node, ast.Expr)
            and isinstance(node.value, ast.Constant)
            and isinstance(node.value.value, str)
        ):
            docs[prev.target.id] = " ".join(node.value.value.split())
    return docs


def _plain(text: str) -> str:
    """Docstring text for ``--help``: Sphinx roles and double backquotes removed."""
    text = re.sub(r":[a-z]+:`~?([^`]+)`", lambda m: m.group(1).split(".")[-1], text)
    return text.replace("``", "").replace("%", "%%")


def _add_dataclass_arguments(
    parser: argparse.ArgumentParser | argparse._ArgumentGroup,
    cls: type,
    skip: tuple[str, ...] = (),
    unset_defaults: bool = False,
) -> None:
    """One ``--field-name`` flag per field of dataclass ``cls``, its docstring as the help.

    With ``unset_defaults`` every flag defaults to None (so a run can tell which were given) and
    the help shows the dataclass default.
    """
    docs = _field_docs(cls)
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        if f.name in skip:
            continue
        flag = "--" + f.name.replace("_", "-")
        default = None if unset_defaults else f.default
        shown = f"(default: {f.default})" if unset_defaults else "(%(default)s)"
        help_text = f"{_plain(docs.get(f.name, ''))} {shown}"
        hint = hints[f.name]
        if hint is bool or hint == (bool | None):
            parser.add_argument(
                flag, action=argparse.BooleanOptionalAction, default=default, help=help_text
            )
            continue
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        typ = args[0] if args else hint
        kwargs: dict = {"default": default, "help": help_text}
        if typing.get_origin(hint) is tuple:
            kwargs.update(type=int, nargs="+", metavar="N")
        else:
            kwargs["type"] = typ
        parser.add_argument(flag, **kwargs)


def _add_agent_arguments(group: argparse._ArgumentGroup) -> None:
    """One flag per :data:`agents.spec.AGENT_SETTINGS` entry, documented by its config field."""
    from agents.spec import AGENT_SETTINGS

    for name, (cls, applies) in AGENT_SETTINGS.items():
        field = {f.name: f for f in dataclasses.fields(cls)}[name]
        hint = typing.get_type_hints(cls)[name]
        shown = applies if "default:" in applies else f"{applies}; default {field.default}"
        help_text = f"{_plain(_field_docs(cls).get(name, ''))} [{shown}]"
        flag = "--" + name.replace("_", "-")
        if hint is bool:
            group.add_argument(flag, action=argparse.BooleanOptionalAction, default=None,
                               help=help_text)  # fmt: skip
            continue
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        group.add_argument(flag, type=args[0] if args else hint, default=None, help=help_text)


def _add_train_arguments(parser: argparse.ArgumentParser) -> None:
    from agents.train import ALGOS, TrainSpec
    from pbrl_gym.config import PreferenceConfig

    _add_dataclass_arguments(parser, TrainSpec, skip=("preference", "agent"), unset_defaults=True)
    _add_agent_arguments(parser.add_argument_group("agent settings (unset: the agent's)"))
    for action in parser._actions:
        if action.dest == "algo":
            action.metavar = "{" + ",".join(ALGOS) + ",...}"
    group = parser.add_argument_group(
        "preference settings (pbrl_gym.PreferenceConfig; unset: the algorithm's)"
    )
    _add_dataclass_arguments(group, PreferenceConfig, unset_defaults=True)
    parser.add_argument(
        "--resume", metavar="DIR", default=None, help="continue the stopped run in DIR"
    )
    parser.add_argument(
        "--overwrite",
        action="store_true",
        help="replace an earlier run in --out (without it a used folder is refused)",
    )


def _run_train(args: argparse.Namespace) -> int:
    from agents.spec import AGENT_SETTINGS
    from agents.train import TrainSpec, resume_spec, train
    from pbrl_gym.config import PreferenceConfig
    from pbrl_gym.errors import ConfigError

    given = {
        f.name: getattr(args, f.name)
        for f in dataclasses.fields(TrainSpec)
        if f.name not in ("preference", "agent") and getattr(args, f.name) is not None
    }
    agent = {
        name: getattr(args, name) for name in AGENT_SETTINGS if getattr(args, name) is not None
    }
    preference = {
        name: getattr(args, name)
        for name in PreferenceConfig.field_names()
        if getattr(args, name) is not None
    }
    if "reward_hidden_sizes" in preference:
        preference["reward_hidden_sizes"] = tuple(preference["reward_hidden_sizes"])
    if args.resume is not None:
        if args.overwrite:
            raise ConfigError(
                f"--resume {args.resume}: --overwrite replaces a run and --resume continues "
                "one; give one of them."
            )
        spec = resume_spec(args.resume, given, {**agent, **preference})
    else:
        spec = TrainSpec(**given, preference=preference, agent=agent)
    try:
        summary = train(spec, resume=args.resume, overwrite=args.overwrite)
    except KeyboardInterrupt:
        return 130
    out = args.resume or spec.out_dir
    lines = [f"{k} = {v:.4g}" for k, v in summary.items()]
    print("final evaluation (true reward):\n  " + "\n  ".join(lines))
    files = "config.json, metrics.jsonl, checkpoint.pt, eval.json"
    if os.path.exists(os.path.join(out, "train.rrd")):
        files += f", *.rrd (open with: rerun {out}/train.rrd)"
    print(f"outputs in {out}/: {files}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``pbrl-gym`` console script.

    Args:
        argv: Arguments without the program name; ``None`` reads ``sys.argv``.

    Returns:
        The process exit status.
    """
    parser = argparse.ArgumentParser(
        prog="pbrl-gym", description=__doc__.split("\n\n")[0], allow_abbrev=False
    )
    sub = parser.add_subparsers(dest="command", required=True)
    demo = sub.add_parser(
        "demo",
        allow_abbrev=False,
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
        help="label pairs of a MuJoCo env with a scripted teacher and fit the reward ensemble",
    )
    from pbrl_gym import demo as demo_module

    demo_module.add_arguments(demo)
    train = sub.add_parser(
        "train",
        allow_abbrev=False,
        help="train STAR / PEBBLE / sac-true from scripted preferences and evaluate it",
    )
    _add_train_arguments(train)
    from agents.offline import cli as offline_cli

    offline_cli.add_train_arguments(
        sub.add_parser(
            "train-offline",
            allow_abbrev=False,
            help="offline STAR / IQL / TD3+BC on a Minari dataset and evaluate it",
        )
    )
    offline_cli.add_collect_arguments(
        sub.add_parser(
            "collect",
            allow_abbrev=False,
            help="write a Minari dataset of a trained agent's noisy episodes",
        )
    )
    label = sub.add_parser(
        "label",
        allow_abbrev=False,
        help="label a --teacher web run's queued pairs on the web page, without training",
    )
    from pbrl_gym.human import label_cli

    label_cli.add_arguments(label)
    from pbrl_gym.sweep import cli as sweep_cli  # argparse only; Ray and rliable load on use

    sweep_cli.add_sweep_arguments(
        sub.add_parser("sweep", allow_abbrev=False, help="run a sweep file's train runs")
    )
    sweep_cli.add_report_arguments(
        sub.add_parser("report", allow_abbrev=False, help="score a sweep folder")
    )
    commands = {
        "demo": demo_module.run,
        "train": _run_train,
        "train-offline": offline_cli.run_train,
        "collect": offline_cli.run_collect,
        "label": label_cli.run,
        "sweep": sweep_cli.run_sweep_command,
        "report": sweep_cli.run_report_command,
    }
    args = parser.parse_args(argv)
    from pbrl_gym.errors import PbRLError

    try:
        return commands[args.command](args)
    except (PbRLError, FileNotFoundError) as exc:
        print(f"pbrl-gym {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # an --out that cannot be made or written, a full disk, ...
        where = f" ({exc.filename})" if exc.filename else ""
        print(f"pbrl-gym {args.command}: error: {exc.strerror or exc}{where}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
