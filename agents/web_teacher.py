"""``pbrl-gym train --teacher web``: people label each feedback round on a web page.

See :class:`pbrl_gym.human.WebTeacher`; this module only wires it into a training run.
"""

from __future__ import annotations

import sys
from typing import Any

import gymnasium as gym

from pbrl_gym.errors import ConfigError

__all__ = ["web_env_kwargs", "web_teacher", "close_web_teacher"]


def web_env_kwargs(probe: gym.Env, env_kwargs: dict[str, Any]) -> dict[str, Any]:
    """The training env's ``gym.make`` keyword arguments under ``--teacher web``.

    An env whose states the labelling page cannot restore (anything but MuJoCo, DMControl and
    Sokoban) is replayed from frames recorded while it runs, so it is made with
    ``render_mode="rgb_array"`` unless ``--env-kwargs`` names a render mode.
    """
    from pbrl_gym.human.replay import restores_state

    if restores_state(probe) or "render_mode" in env_kwargs:
        return env_kwargs
    return {**env_kwargs, "render_mode": "rgb_array"}


def web_teacher(spec: Any, env: gym.Env, bar: Any) -> Any:
    """Label ``env``'s queries on the web page (``--teacher web``)."""
    from agents.common.interrupt import stop_requested
    from pbrl_gym import find_preference_env
    from pbrl_gym.human import WebTeacher, WebTeacherConfig

    pref = find_preference_env(env)
    if pref is None:
        raise ConfigError(
            f"--teacher web: --algo {spec.algo} trains on the true reward and asks no "
            "preferences. Drop --teacher web, or pick a learned-reward algorithm."
        )
    desc = bar.desc if bar is not None else ""

    def status(text: str) -> None:
        if bar is None:
            print(text, file=sys.stderr)
            return
        bar.write(text)
        bar.set_description(f"{desc} [waiting for labels]" if "waiting" in text else desc)

    config = WebTeacherConfig(
        host=spec.label_host, port=spec.label_port, timeout_s=spec.label_timeout,
        overlap=spec.label_overlap, seed=spec.seed,
    )  # fmt: skip
    teacher = WebTeacher(spec.out, config, status=status)
    teacher.stop_waiting = stop_requested  # Ctrl-C ends a round's wait for people
    pref.session.teacher = teacher
    teacher.attach(pref)
    return teacher


def close_web_teacher(teacher: Any, take_answers: bool = True) -> dict[str, float]:
    """Train on the answers that came in since the last round (``take_answers``; the run's
    final checkpoint is saved after this), print the labelling summary and stop the page;
    returns its figures for ``eval.json``. A stopped run passes ``take_answers=False``: its
    checkpoint is already saved, and those answers stay queued for the resumed run."""
    from pbrl_gym.human.annotators import agreement_text

    try:
        if take_answers and teacher.session is not None:
            info = teacher.session.flush_teacher()
            if info is not None:
                print(f"trained on the answers that came in since the last round: "
                      f"{int(info['num_feedback'])} labels in all", file=sys.stderr)  # fmt: skip
    except BaseException:
        teacher.close()
        raise
    progress = teacher.queue.progress()
    counts = ", ".join(f"{k}: {v}" for k, v in progress["by_annotator"].items()) or "none"
    agree = progress["agreement"]
    print(f"labels by annotator: {counts}; {agreement_text(agree)}", file=sys.stderr)
    out = {"web/wait_s": teacher.wait_s, "web/render_s": teacher.render_s,
           "web/answers": float(sum(progress["by_annotator"].values()))}  # fmt: skip
    teacher.close()
    return out
