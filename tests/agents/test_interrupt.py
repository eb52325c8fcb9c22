from __future__ import annotations

import json
import signal

import pytest
import torch

from agents.common.interrupt import DeferredInterrupt, StopRequested, stop_point, stop_requested
from pbrl_gym.cli import main
from pbrl_gym.reward_model import RewardModel

RUN = ["train", "--env", "Pendulum-v1", "--steps", "400", "--hidden", "16", "--batch", "16",
       "--eval-episodes", "1", "--eval-every", "200", "--no-progress", "--no-rerun",
       "--segment-length", "20", "--max-feedback", "40", "--queries-per-feedback", "10",
       "--feedback-every", "50", "--reward-updates", "5"]  # fmt: skip


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def test_the_first_sigint_waits_for_a_stop_point_and_the_second_stops_at_once():
    before = signal.getsignal(signal.SIGINT)
    with DeferredInterrupt() as stop:
        stop_point()  # nothing asked yet
        assert not stop_requested()
        signal.raise_signal(signal.SIGINT)
        assert stop.requested and stop_requested()
        with pytest.raises(StopRequested):
            stop_point()
        with pytest.raises(KeyboardInterrupt) as hard:
            signal.raise_signal(signal.SIGINT)
        assert not isinstance(hard.value, StopRequested)
    assert signal.getsignal(signal.SIGINT) is before
    stop_point()  # outside the context manager it never raises
    assert not stop_requested()


def _feedback_rows(out):
    rows = [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines()]
    return [(r["step"], r["queries"], r["labels"]) for r in rows if r["event"] == "feedback"]


def _sigint_in_reward_training(monkeypatch, call, times=1):
    """SIGINT delivered ``times`` times while the reward model trains for the ``call``-th time
    (once per feedback round)."""
    train, calls = RewardModel.train, []

    def interrupted(self, *args, **kwargs):
        calls.append(1)
        if len(calls) == call:
            for _ in range(times):
                signal.raise_signal(signal.SIGINT)
        return train(self, *args, **kwargs)

    monkeypatch.setattr(RewardModel, "train", interrupted)


def test_ctrl_c_in_a_feedback_round_stops_after_it_and_the_resumed_run_asks_no_label_twice(
    tmp_path, monkeypatch, capsys
):
    straight = tmp_path / "straight"
    assert main([*RUN, "--out", str(straight)]) == 0
    expected = _feedback_rows(straight)
    assert [q for _, q, _ in expected] == [10, 20, 30, 40]

    out = tmp_path / "stopped"
    with monkeypatch.context() as m:
        _sigint_in_reward_training(m, call=2)  # the second round's reward update
        assert main([*RUN, "--out", str(out)]) == 130
    err = capsys.readouterr().err
    step = expected[1][0] + 1  # the round finished, and the step after it
    assert f"stopped at step {step}; continue with: pbrl-gym train --resume {out}" in err
    assert json.loads((out / "checkpoint.json").read_text())["num_steps"] == step
    checkpoint = torch.load(out / "checkpoint.pt", weights_only=False)
    assert checkpoint["num_steps"] == step
    assert _feedback_rows(out) == expected[:2]  # the round's row was written before the stop

    assert main(["train", "--resume", str(out), "--no-progress"]) == 0
    assert _feedback_rows(out) == expected  # same rounds, same steps, same label counts
    summary = json.loads((out / "eval.json").read_text())
    assert summary["queries"] == summary["labels"] == 40


def test_a_second_ctrl_c_stops_at_once_and_keeps_the_last_whole_checkpoint(
    tmp_path, monkeypatch, capsys
):
    out = tmp_path / "run"
    with monkeypatch.context() as m:
        _sigint_in_reward_training(m, call=4, times=2)  # twice in the round after step 200
        assert main([*RUN, "--out", str(out)]) == 130
    err = capsys.readouterr().err
    assert "press Ctrl-C again to stop at once without saving" in err
    assert "stopped without saving; the last checkpoint is at step 200" in err
    assert json.loads((out / "checkpoint.json").read_text())["num_steps"] == 200
    assert main(["train", "--resume", str(out), "--no-progress"]) == 0
    assert [q for _, q, _ in _feedback_rows(out)] == [10, 20, 30, 40]
