"""``pbrl-gym label RUN_DIR``: label a run's queued pairs without training (label now, train
later: ``pbrl-gym train --resume RUN_DIR`` trains on the answers at its next feedback round).

Example:
    >>> main(["label", "--help"])  # doctest: +SKIP
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

from pbrl_gym.errors import ConfigError
from pbrl_gym.human.annotators import agreement_text
from pbrl_gym.human.export import decode_payload, export_labels
from pbrl_gym.human.queue import LabelQueue
from pbrl_gym.human.runner import LabelServer
from pbrl_gym.human.teacher import CLIPS_DIR, QUEUE_FILE, render_pair

__all__ = ["add_arguments", "run"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The ``pbrl-gym label`` flags."""
    parser.add_argument("run_dir", metavar="RUN_DIR", help="folder of a --teacher web run")
    parser.add_argument("--host", default="127.0.0.1", help="interface to serve on (%(default)s)")
    parser.add_argument("--port", type=int, default=0, help="port; 0 picks a free one")
    parser.add_argument(
        "--export", metavar="FILE", default=None, help="write every answer as JSONL and exit"
    )
    parser.add_argument(
        "--until-done", action="store_true", help="stop once no pair waits for an answer"
    )


def _render_missing(run_dir: str, queue: LabelQueue) -> int:
    """Render pairs a stopped run queued but never finished rendering."""
    pending = queue.pending_render()
    if not pending:
        return 0
    from agents.common.envs import make_base_env  # the run's own env, as it was built
    from pbrl_gym.human.replay import state_adapter

    with open(os.path.join(run_dir, "config.json"), encoding="utf-8") as f:
        config = json.load(f)
    spec = config["env_spec"]
    env = make_base_env(spec["env_id"], spec.get("env_kwargs"))
    env.reset(seed=0)
    adapter = state_adapter(env)
    for key, payload in pending:
        render_pair(adapter, decode_payload(payload), os.path.join(run_dir, CLIPS_DIR), key, 20.0)
        queue.set_ready(key)
    adapter.close()
    env.close()
    return len(pending)


def run(args: argparse.Namespace) -> int:
    """Serve ``RUN_DIR``'s queue until Ctrl-C (or until done), then print a summary."""
    path = os.path.join(args.run_dir, QUEUE_FILE)
    if not os.path.exists(path):
        raise ConfigError(
            f"pbrl-gym label {args.run_dir!r}: no {QUEUE_FILE} there; it is written by "
            "`pbrl-gym train --teacher web --out DIR`."
        )
    queue = LabelQueue(path)
    if args.export is not None:
        n = export_labels(queue, args.export)
        print(f"wrote {n} answers to {args.export}")
        return 0
    from pathlib import Path

    rendered = _render_missing(args.run_dir, queue)
    if rendered:
        print(f"rendered {rendered} pairs the run left unfinished", file=sys.stderr)
    server = LabelServer(queue, Path(args.run_dir) / CLIPS_DIR, args.host, args.port).start()
    print(f"labelling page: {server.url}", flush=True)
    try:
        while not (args.until_done and queue.unanswered() == 0):
            time.sleep(0.5)
    except KeyboardInterrupt:
        pass
    finally:
        server.stop()
    p = queue.progress()
    counts = ", ".join(f"{k}: {v}" for k, v in p["by_annotator"].items()) or "none"
    agree = p["agreement"]
    print(f"{p['labelled_total']} of {p['asked_total']} pairs labelled; by annotator: {counts}; "
          f"{agreement_text(agree)}")  # fmt: skip
    queue.close()
    return 0
