from __future__ import annotations

import warnings

import numpy as np
import pytest

from pbrl_gym.errors import ConfigError
from pbrl_gym.viz import RerunLogger
from tests.rrd_reading import read_rrd, rrd_times


def test_logger_writes_documented_entity_paths(tmp_path):
    path = tmp_path / "run.rrd"
    with RerunLogger(path) as log:
        log("episode", 10, {"return_true": 3.0, "return_learned": 1.5, "length": 10})
        log("feedback", 20, {"accuracy": 0.9, "loss": 0.3, "labels": 10})
        log("eval", 30, {"q/estimate": 5.0, "q/true_discounted": 4.0})
        log("train", 30, {"critic_loss": 0.5})
        log.log_reward_traces(30, [np.array([0.1, 0.2]), np.array([0.3])], [[1.0, 2.0], [3.0]])
    data = read_rrd(path)
    assert data["episode/return_true"] == [3.0] and data["episode/return_learned"] == [1.5]
    assert data["reward_model/accuracy"] == [0.9] and data["feedback/labels"] == [10.0]
    assert data["q/estimate"] == [5.0] and data["q/true_discounted"] == [4.0]
    assert data["train/critic_loss"] == [0.5]
    assert data["reward/true"] == [1.0, 2.0, 3.0]
    assert data["reward/learned"] == pytest.approx([0.1, 0.2, 0.3])


def test_reward_traces_shape_mismatch(tmp_path):
    with RerunLogger(tmp_path / "a.rrd") as log:
        with pytest.raises(ConfigError, match="same length"):
            log.log_reward_traces(0, [[0.1]], [[1.0, 2.0]])


def test_path_must_end_in_rrd(tmp_path):
    with pytest.raises(ConfigError, match="ending in '.rrd'"):
        RerunLogger(tmp_path / "a.txt")


def test_recording_carries_the_blueprint_frames_and_feedback_pairs(tmp_path):
    from rerun.chunk import RrdReader

    path = tmp_path / "run.rrd"
    with RerunLogger(path) as log:
        log.log_reward_traces(100, [np.array([0.1, 0.2, 0.3])], [[1.0, 2.0, 3.0]])
        log.log_episode_frames(100, np.zeros((4, 8, 8, 3), np.uint8), every=20)
        log.log_feedback_pairs(50, np.array([0, 1]), (np.array([1.0, 2.0]), np.array([3.0, 0.5])),
                               np.array([1.0, 0.0]), teacher="web:ana")  # fmt: skip
    reader = RrdReader(str(path))
    assert [e.kind for e in reader.blueprints()] == ["blueprint"]
    rows: dict[str, int] = {}
    steps: dict[str, list[int]] = {}
    texts = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for chunk in reader.stream():
            rb = chunk.to_record_batch()
            rows[chunk.entity_path] = rows.get(chunk.entity_path, 0) + rb.num_rows
            if "step" in rb.schema.names:
                steps.setdefault(chunk.entity_path, []).extend(rb.column("step").to_pylist())
            if "TextDocument:text" in rb.schema.names:
                texts += [t[0] for t in rb.column("TextDocument:text").to_pylist()]
    assert rows["/eval/video"] == 4 and steps["/eval/video"] == [100, 120, 140, 160]
    # Evaluation traces lie on the training-step timeline from the evaluation's step on.
    assert steps["/reward/learned"] == [100, 101, 102]
    assert (
        len(texts) == 1
        and "| 00000001 | 2.00 | 0.50 | first |" in texts[0]
        and "web:ana" in texts[0]
    )


def test_evaluations_fill_their_span_of_the_step_timeline_and_continue_eval_step(tmp_path):
    path = tmp_path / "run.rrd"
    with RerunLogger(path, eval_offset=7) as log:  # as a resumed run at its checkpoint
        log.log_reward_traces(100, [np.arange(5.0)], [np.arange(5.0)], span=3)
        log.log_episode_frames(100, np.zeros((3, 8, 8, 3), np.uint8), every=2, span=3)
        log("eval", 100, {"q/estimate": 1.0, "q/true_discounted": -50.0,
                          "q/learned_discounted": 2.0})  # fmt: skip
        assert log.eval_offset == 12
    times = rrd_times(path)
    # the first 3 steps on both timelines, the last 2 on eval_step only: no overlap with the
    # next evaluation, 3 steps later
    assert times["reward/true"] == [(100, 7), (101, 8), (102, 9), (None, 10), (None, 11)]
    assert times["eval/video"] == [(100, 7), (102, 9), (None, 11)]
    assert times["q/estimate"] == [(100, None)]  # eval_step does not stick to later events
    data = read_rrd(path)
    assert data["q/reference"] == [2.0]  # the learned return: the critic's units
