"""The training run behind ``pbrl-gym train``: env, agent, schedule, logs, checkpoint, resume.

A run writes to its output folder:

* ``config.json``: the :class:`~agents.spec.TrainSpec` (with the env's defaults filled in,
  listed under ``env_defaults``; see :mod:`agents.presets`), the resolved preference settings,
  the agent configuration and the env spec;
* ``metrics.jsonl``: one JSON object per event (``episode``, ``train``, ``feedback``, ``eval``);
* ``checkpoint.pt``: agent, reward model and preference data (``agents.load`` reads it),
  rewritten at every intermediate evaluation, on Ctrl-C and at the end;
* ``checkpoint.json``: the checkpoint's step and the length of ``metrics.jsonl`` when it was
  saved. ``--resume`` cuts ``metrics.jsonl`` back to that length, so the rows a run killed
  after its last checkpoint logged past it are not kept next to the resumed run's own;
* ``train.rrd`` (``train-resume-N.rrd`` after resumes, same recording id): see
  :mod:`pbrl_gym.viz`;
* ``eval.json``: the final evaluation on the true reward, and the process's peak resident
  memory (``peak_rss_mb``).

Example:
    >>> import tempfile
    >>> spec = TrainSpec(env="Pendulum-v1", algo="star", steps=300, out=tempfile.mkdtemp(),
    ...                  preference={"max_feedback": 20}, hidden=32, batch=32, eval_episodes=1,
    ...                  progress=False)
    >>> summary = train(spec, overwrite=True)
    >>> sorted(k for k in summary if k.startswith("eval/return"))
    ['eval/return_learned', 'eval/return_true', 'eval/return_true_std']
"""

from __future__ import annotations

import dataclasses
import json
import os
import pickle
import resource
import sys
import time
from dataclasses import replace
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from agents import registry
from agents.common.envs import make_base_env, make_env
from agents.common.interrupt import DeferredInterrupt, StopRequested, stop_point
from agents.common.run_folder import replace_earlier_run
from agents.evaluation import evaluate
from agents.presets import with_env_defaults
from agents.spec import (
    ALGOS,
    SPEC_FORMAT,
    TrainSpec,
    agent_config,
    preference_config,
    resolve,
    saved_spec,
    schedule_for,
)
from pbrl_gym._files import replaced
from pbrl_gym.errors import ConfigError, FeedbackError, PbRLError

__all__ = ["TrainSpec", "ALGOS", "saved_spec", "schedule_for", "train"]

RUN_FILES = ("config.json", "checkpoint.pt", "checkpoint.json", "eval.json", "metrics.jsonl")
WEB_FILES = ("web_queue.sqlite", "clips")
"""A ``--teacher web`` run's queue and clip folder (``pbrl_gym.human.teacher.QUEUE_FILE`` and
``CLIPS_DIR``, named here so that train needs no web extra): ``--overwrite`` removes them too,
so that a new run never trains on answers given to an earlier one."""


class _RunLogger:
    """metrics.jsonl + Rerun + progress-bar postfix, as one agent logger."""

    def __init__(self, out: str, rerun: Any, bar: Any) -> None:
        # Appends: a resumed run continues the file; a fresh run has removed it first.
        self.file = open(os.path.join(out, "metrics.jsonl"), "a", encoding="utf-8")  # noqa: SIM115
        self.rerun, self.bar = rerun, bar
        self.pref: Any = None  # the PreferenceEnv, whose labelled pairs each round logs
        self.pairs_logged = 0
        self.postfix: dict[str, str] = {}
        self.t0 = time.perf_counter()

    def __call__(self, event: str, step: int, info: dict[str, float]) -> None:
        row = {"event": event, "step": step, "time": round(time.perf_counter() - self.t0, 3)}
        row.update({k: float(v) for k, v in info.items()})
        self.file.write(json.dumps(row) + "\n")
        if event != "train":
            self.file.flush()
        if self.rerun is not None:
            self.rerun(event, step, info)
            if event == "feedback" and self.pref is not None:
                self._log_pairs(step)
        if event == "episode":
            self.postfix["return"] = f"{info['return_true']:.1f}"
        elif event == "feedback":
            self.postfix["labels"] = f"{info.get('labels', 0):.0f}"
            self.postfix["acc"] = f"{info.get('accuracy', float('nan')):.2f}"
        elif event == "eval":
            self.postfix["eval"] = f"{info.get('eval/return_true', float('nan')):.1f}"
        if self.bar is not None and event != "train":
            self.bar.set_postfix(self.postfix, refresh=False)

    def _log_pairs(self, step: int) -> None:
        """The pairs labelled since the last round, as a table in the recording."""
        data = self.pref.preference_data()
        if len(data) <= self.pairs_logged:
            return
        new = data.select(np.arange(self.pairs_logged, len(data)))
        self.pairs_logged = len(data)
        returns = (new.true_rewards0.sum(1), new.true_rewards1.sum(1))
        teacher = "+".join(sorted(set(new.teachers)))
        self.rerun.log_feedback_pairs(step, new.ids, returns, new.labels, teacher)

    def close(self) -> None:
        self.file.close()


def _evaluate(
    agent: Any, env: gym.Env, episodes: int, step: int, log: _RunLogger, span: int
) -> dict:
    """Evaluate, log, and record traces and a video that fill at most ``span`` steps of the
    recording's step timeline (the interval to the next evaluation)."""
    if hasattr(env, "arm"):  # an EpisodeTape: a short video of the first episode
        env.arm()
    res = evaluate(agent, env, episodes=episodes, seed=10_000 + step)
    summary = res.summary()
    log("eval", step, summary)
    if log.rerun is not None:
        log.rerun.log_reward_traces(step, res.rewards_learned, res.rewards_true, span=span)
        frames = env.frames() if hasattr(env, "frames") else None
        if frames is not None:
            log.rerun.log_episode_frames(step, frames, env.every, span=span)
    return summary


CHECKPOINT_MARK = "checkpoint.json"  # one of RUN_FILES


def _save_checkpoint(agent: Any, out: str, log: _RunLogger) -> None:
    """Save ``checkpoint.pt`` and record the step and the metrics written so far beside it."""
    agent.save(os.path.join(out, "checkpoint.pt"))
    log.file.flush()
    mark = os.path.join(out, CHECKPOINT_MARK)
    state = {"num_steps": int(agent.num_steps), "metrics_bytes": log.file.tell()}
    if log.rerun is not None:  # a resumed recording continues the eval_step timeline here
        state["eval_offset"] = log.rerun.eval_offset
    with replaced(mark) as tmp, open(tmp, "w", encoding="utf-8") as f:  # as checkpoint.pt is
        json.dump(state, f)


def _train_steps(
    agent: Any,
    spec: TrainSpec,
    out: str,
    log: _RunLogger,
    eval_env: gym.Env,
    every: int,
    bar: Any,
) -> None:
    """Train to ``spec.steps`` with evaluations, checkpoints and snapshots on their schedules,
    and save a checkpoint before the final evaluation (a stop during it loses no training)."""
    snap = spec.snapshot_every
    while agent.num_steps < spec.steps:
        target = min(spec.steps, (agent.num_steps // every + 1) * every)
        if snap is not None:
            target = min(target, (agent.num_steps // snap + 1) * snap)
        agent.learn(target, logger=log, progress=bar)
        if snap is not None and agent.num_steps % snap == 0:
            _save_snapshot(agent, out)
        if agent.num_steps < spec.steps and agent.num_steps % every == 0:
            _evaluate(agent, eval_env, 1, agent.num_steps, log, every)
            _save_checkpoint(agent, out, log)
    stop_point()  # a stop asked during the last evaluation or snapshot
    _save_checkpoint(agent, out, log)


def _stopped(web: Any, message: str) -> None:
    """Close the labelling page (if any) of a run stopped by Ctrl-C, and say how to go on."""
    if web is not None:
        from agents.web_teacher import close_web_teacher

        close_web_teacher(web)
    print(f"\n{message}", file=sys.stderr)


def _saved_step(out: str) -> int | str:
    """The step of the checkpoint in ``out`` (``"none"`` without one)."""
    return _checkpoint_mark(out).get("num_steps", "none")


def _save_snapshot(agent: Any, out: str) -> None:
    nets = agent.backbone.nets
    snapshot = {"step": agent.num_steps, "actor": nets.actor.state_dict()}
    if hasattr(nets, "actor_target"):
        snapshot["actor_target"] = nets.actor_target.state_dict()
    os.makedirs(os.path.join(out, "snapshots"), exist_ok=True)
    torch.save(snapshot, os.path.join(out, "snapshots", f"actor_{agent.num_steps:07d}.pt"))


def _recording_env_kwargs(probe: gym.Env, env_kwargs: dict[str, Any]) -> dict[str, Any]:
    """The evaluation env's ``gym.make`` keyword arguments when the run is recorded: an env the
    recording cannot replay from states (classic control) renders its frames, where it can."""
    from agents.web_teacher import web_env_kwargs

    if "rgb_array" not in (probe.metadata or {}).get("render_modes", ()):
        return env_kwargs
    return web_env_kwargs(probe, env_kwargs)  # the labelling page's rule


def _checkpoint_mark(out: str) -> dict[str, Any]:
    """What :func:`_save_checkpoint` recorded beside the checkpoint; ``{}`` without the file."""
    mark_path = os.path.join(out, CHECKPOINT_MARK)
    if not os.path.exists(mark_path):
        return {}
    try:
        with open(mark_path, encoding="utf-8") as f:
            return dict(json.load(f))
    except (ValueError, TypeError) as exc:
        raise ConfigError(
            f"--resume {out!r}: {CHECKPOINT_MARK} is damaged ({exc}); it is rewritten at every "
            "checkpoint, so delete it to resume without trimming metrics.jsonl."
        ) from None


def _drop_rows_after_checkpoint(out: str, num_steps: int) -> None:
    """Cut ``metrics.jsonl`` back to its length when the checkpoint of step ``num_steps`` was
    saved: a run killed later had logged rows past it, which the resumed run logs again."""
    metrics = os.path.join(out, "metrics.jsonl")
    mark = _checkpoint_mark(out)
    if not (mark and os.path.exists(metrics)):
        return
    size = os.path.getsize(metrics)
    if mark.get("num_steps") != num_steps or size <= mark.get("metrics_bytes", size):
        return
    with open(metrics, "r+b") as f:
        f.truncate(mark["metrics_bytes"])
    print(f"{out}: dropped the metrics.jsonl rows logged after the checkpoint of step "
          f"{num_steps} ({size - mark['metrics_bytes']} bytes)", file=sys.stderr)  # fmt: skip


def _prepare_fresh_run(out: str, overwrite: bool) -> None:
    """Refuse a fresh run into a folder holding an earlier run unless ``overwrite``; with it,
    remove the earlier run's files (mixing two runs' metrics, or keeping a checkpoint that does
    not match the new config.json, would mislead)."""
    names = list(RUN_FILES) + list(WEB_FILES) + ["train.rrd"]
    names += [n for n in os.listdir(out) if n.startswith("train-resume-") and n.endswith(".rrd")]

    def refusal(stale: list[str]) -> str:
        return (f"--out {out}: the folder holds an earlier run ({', '.join(stale)}); continue it "
                f"with `pbrl-gym train --resume {out}`, replace it with --overwrite, or choose "
                "another --out.")  # fmt: skip

    stale = replace_earlier_run(out, names, overwrite, refusal)
    if stale:
        print(f"{out}: removed the earlier run's {', '.join(stale)} (--overwrite)", file=sys.stderr)


def _load_checkpoint(path: str, env: Any, device: str) -> Any:
    """``registry.load``, with a damaged file named as such."""
    try:
        return registry.load(path, env=env, device=device)
    except PbRLError:
        raise
    except (RuntimeError, EOFError, pickle.UnpicklingError, KeyError, AttributeError) as exc:
        raise registry.CheckpointError(
            f"--resume: {path} is not a checkpoint pbrl-gym train wrote, or is damaged "
            f"({type(exc).__name__}: {exc})."
        ) from None


#: The options ``--resume`` takes from the command line; the rest come from the run's
#: config.json.
RESUME_FLAGS = ("steps", "progress", "device", "threads")


def _resumed_spec(spec: TrainSpec, resume: str) -> tuple[TrainSpec, dict[str, Any]]:
    cfg_path = os.path.join(resume, "config.json")
    if not (os.path.exists(cfg_path) and os.path.exists(os.path.join(resume, "checkpoint.pt"))):
        raise ConfigError(
            f"--resume {resume!r}: expected config.json and checkpoint.pt written by "
            "pbrl-gym train in that folder."
        )
    try:
        with open(cfg_path, encoding="utf-8") as f:
            saved = json.load(f)
        old = saved_spec(saved)
    except ConfigError:
        raise
    except (ValueError, KeyError, TypeError, AttributeError) as exc:  # JSON, layout, encoding
        raise ConfigError(
            f"--resume {resume!r}: config.json is not one pbrl-gym train wrote, or is damaged "
            f"({type(exc).__name__}: {exc})."
        ) from None
    if spec.steps != TrainSpec.steps and spec.steps < old.steps:
        raise ConfigError(
            f"--resume {resume!r}: --steps {spec.steps} is fewer than the run's {old.steps}; a "
            "resumed run goes on to its planned steps, or to more with a larger --steps."
        )
    steps = spec.steps if spec.steps != TrainSpec.steps else old.steps
    taken = {name: getattr(spec, name) for name in RESUME_FLAGS}
    spec = replace(old, out=resume, **{**taken, "steps": steps})
    return spec, saved


def train(spec: TrainSpec, resume: str | None = None, overwrite: bool = False) -> dict[str, float]:
    """Run (or, with ``resume=DIR``, continue) a training run; returns the final evaluation.

    Args:
        spec: Run options; with ``resume`` only ``steps`` (if larger), ``progress``,
            ``device`` and ``threads`` are taken from it, the rest from ``DIR/config.json``.
        resume: Folder of a stopped run.
        overwrite: Replace an earlier run in ``spec.out`` (otherwise refused).

    Raises:
        ConfigError: Unknown algorithm, unsupported action space, a used output folder, or an
            invalid resume folder.
        FeedbackError: A learned-reward run that ended without a single label (its outputs are
            written first).
    """
    saved: dict[str, Any] = {}
    if resume is not None:
        spec, saved = _resumed_spec(spec, resume)
    out = spec.out_dir
    if os.path.exists(out) and not os.path.isdir(out):
        raise ConfigError(f"--out {out!r}: expected a folder (or a new path); it is a file.")
    if spec.device.startswith("cuda") and not torch.cuda.is_available():
        raise ConfigError(
            f"--device {spec.device}: this torch build sees no CUDA device "
            f"(torch {torch.__version__}); use --device cpu."
        )
    torch.set_num_threads(spec.threads)
    os.makedirs(out, exist_ok=True)
    if resume is None:
        _prepare_fresh_run(out, overwrite)
        spec, filled = with_env_defaults(replace(spec, out=out))
        if filled:
            print(f"pbrl-gym train: {spec.env} defaults applied (an explicit flag overrides "
                  f"each): {json.dumps(filled)}", file=sys.stderr)  # fmt: skip
    else:
        filled = saved.get("env_defaults", {})
    env_kwargs = spec.make_kwargs()
    try:
        probe = make_base_env(spec.env, env_kwargs)
    except TypeError as exc:
        if not env_kwargs:
            raise
        raise ConfigError(
            f"--env-kwargs {json.dumps(env_kwargs)}: {spec.env} does not take them ({exc})."
        ) from None
    name, overrides = resolve(spec, probe.action_space)
    train_kwargs = env_kwargs
    if spec.teacher == "web":
        from agents.web_teacher import web_env_kwargs

        train_kwargs = web_env_kwargs(probe, env_kwargs)
    eval_kwargs = _recording_env_kwargs(probe, env_kwargs) if spec.rerun else env_kwargs
    probe.close()
    pref = preference_config(spec)
    env_spec = {
        "env_id": spec.env, "seed": spec.seed,
        "preference": None if pref is None else pref.to_dict(),
    }  # fmt: skip
    if train_kwargs:
        env_spec["env_kwargs"] = train_kwargs
    env = make_env(**env_spec)
    eval_env = make_base_env(spec.env, eval_kwargs)
    if spec.rerun:
        from pbrl_gym.human.replay import EpisodeTape

        eval_env = EpisodeTape(eval_env, every=20, max_frames=50)
    cls = registry.get(name)
    if resume is not None:
        agent = _load_checkpoint(os.path.join(out, "checkpoint.pt"), env, spec.device)
        recording_id = saved.get("recording_id")
        rrd = f"train-resume-{saved.get('resumes', 0) + 1}.rrd"
    else:
        agent = cls(env, agent_config(cls, spec, overrides), seed=spec.seed,
                    device=spec.device, env_spec=env_spec)  # fmt: skip
        recording_id, rrd = None, "train.rrd"
    if spec.snapshot_every is not None and not hasattr(getattr(agent, "backbone", None), "nets"):
        raise ConfigError(
            f"--snapshot-every saves an actor's weights; {name} ({type(agent).__name__}) has none."
        )
    rerun = None
    if spec.rerun:
        from pbrl_gym.viz import RerunLogger

        offset = _checkpoint_mark(out).get("eval_offset", 0) if resume is not None else 0
        rerun = RerunLogger(os.path.join(out, rrd), recording_id=recording_id, eval_offset=offset)
        recording_id = rerun.recording_id
    meta = {
        "format": SPEC_FORMAT, "spec": dataclasses.asdict(spec), "algo": name,
        "preference": env_spec["preference"], "agent_config": agent.cfg.to_dict(),
        "env_spec": env_spec, "env_defaults": filled, "recording_id": recording_id,
        "resumes": (saved.get("resumes", 0) + 1) if resume is not None else 0,
    }  # fmt: skip
    with open(os.path.join(out, "config.json"), "w", encoding="utf-8") as f:
        json.dump(meta, f, indent=2, default=str)
    bar = None
    if spec.progress:
        from tqdm import tqdm

        bar = tqdm(total=spec.steps, initial=agent.num_steps, desc=f"{spec.algo} {spec.env}",
                   unit="step", mininterval=0.5, file=sys.stderr)  # fmt: skip
    if resume is not None:
        _drop_rows_after_checkpoint(out, agent.num_steps)
    web = None
    if spec.teacher == "web":
        from agents.web_teacher import close_web_teacher, web_teacher

        web = web_teacher(spec, env, bar)
    log = _RunLogger(out, rerun, bar)
    log.pref = getattr(agent, "pref_env", None)
    log.pairs_logged = 0 if log.pref is None else log.pref.num_feedback
    every = spec.eval_every or max(spec.steps // 10, 1)
    try:
        with DeferredInterrupt():
            _train_steps(agent, spec, out, log, eval_env, every, bar)
    except KeyboardInterrupt as exc:
        if isinstance(exc, StopRequested):  # between two steps: the state is whole
            _save_checkpoint(agent, out, log)
            where = f"stopped at step {agent.num_steps}"
        else:  # a second Ctrl-C, mid-step: the checkpoint on disk is the last whole one
            where = f"stopped without saving; the last checkpoint is at step {_saved_step(out)}"
        _stopped(web, f"{where}; continue with: pbrl-gym train --resume {out}")
        raise
    finally:
        if bar is not None:
            bar.close()
    try:
        summary = _evaluate(agent, eval_env, spec.eval_episodes, agent.num_steps, log, every)
    except KeyboardInterrupt:
        _stopped(web, f"stopped during the final evaluation; the checkpoint at step "
                      f"{agent.num_steps} is saved, and pbrl-gym train --resume {out} evaluates "
                      "again")  # fmt: skip
        raise
    summary.update(steps=float(agent.num_steps))
    pref_env = getattr(agent, "pref_env", None)
    if pref_env is not None:
        summary.update(labels=float(pref_env.num_feedback), queries=float(pref_env.num_queries))
    if web is not None:
        summary.update(close_web_teacher(web))
    # peak resident memory of this process (of the last one when the run was resumed)
    summary.update(peak_rss_mb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0)
    _save_checkpoint(agent, out, log)
    with open(os.path.join(out, "eval.json"), "w", encoding="utf-8") as f:
        json.dump(summary, f, indent=2)
    log.close()
    eval_env.close()
    if rerun is not None:
        rerun.close()
    if pref_env is not None and pref_env.num_feedback == 0:
        raise FeedbackError(
            f"the run in {out} trained on an untrained learned reward: it got 0 labels "
            f"({pref_env.num_queries} asked). No feedback round found two complete segments of "
            f"{pref_env.segment_length} steps, or the teacher skipped every pair; shorten "
            "--segment-length, raise --steps, or check the teacher. Its outputs are written."
        )
    return summary
