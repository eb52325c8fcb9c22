from __future__ import annotations

import json
import signal

import numpy as np
import pytest
import torch

import agents.offline.loop as offline_loop
import agents.offline.train as offline_train
from agents.common.interrupt import StopRequested
from agents.offline import OfflineAgent, OfflineConfig, from_arrays, resume_offline, train_offline
from pbrl_gym import PreferenceConfig
from pbrl_gym.cli import main
from pbrl_gym.errors import ConfigError

TINY = OfflineConfig(hidden_sizes=(16,), batch_size=32)
RTINY = PreferenceConfig(ensemble_size=2, reward_hidden_sizes=(16,), reward_updates=5)
RUN = dict(feedback=12, steps=30, segment_length=50, agent_config=TINY, reward_config=RTINY,
           eval_episodes=1, log_every=5, checkpoint_every=10)  # fmt: skip

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _sigint_at_update(monkeypatch: pytest.MonkeyPatch, call: int, times: int = 1) -> None:
    """SIGINT ``times`` times inside the agent's ``call``-th gradient step of this start."""
    real, calls = OfflineAgent.update, []

    def update(self, batch=None):
        calls.append(1)
        if len(calls) == call:
            for _ in range(times):
                signal.raise_signal(signal.SIGINT)
        return real(self, batch)

    monkeypatch.setattr(OfflineAgent, "update", update)


def _nets(path) -> dict[str, torch.Tensor]:
    state = torch.load(path, map_location="cpu", weights_only=False)
    return {f"{n}.{k}": v for n, sd in state["nets"].items() for k, v in sd.items()}


@pytest.mark.parametrize("algo", ["star", "td3bc"])
def test_a_run_stopped_by_ctrl_c_and_resumed_ends_as_the_unstopped_run(
    pendulum_id, tmp_path, monkeypatch, algo
):
    whole = train_offline(pendulum_id, algo=algo, out=tmp_path / "whole", **RUN)
    with monkeypatch.context() as m:
        _sigint_at_update(m, call=17)  # between two periodic checkpoints
        with pytest.raises(StopRequested):
            train_offline(pendulum_id, algo=algo, out=tmp_path / "cut", **RUN)
    saved = torch.load(tmp_path / "cut" / "checkpoint.pt", weights_only=False)
    assert saved["num_updates"] == 17 and "resume" in saved  # the step in progress finished
    assert not (tmp_path / "cut" / "eval.json").exists()
    resumed = resume_offline(tmp_path / "cut")
    assert (tmp_path / "cut" / "metrics.jsonl").read_text() == (
        tmp_path / "whole" / "metrics.jsonl"
    ).read_text()
    a, b = _nets(tmp_path / "whole" / "checkpoint.pt"), _nets(tmp_path / "cut" / "checkpoint.pt")
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    for key in ("eval/return_true", "reward/accuracy", "reward/pairs"):
        assert resumed.get(key) == whole.get(key)
    final = torch.load(tmp_path / "cut" / "checkpoint.pt", weights_only=False)
    assert "resume" not in final and final["num_updates"] == 30
    agent = OfflineAgent.load_policy(tmp_path / "cut" / "checkpoint.pt")
    assert agent.predict(np.zeros(3, np.float32)).shape == (1,)
    with pytest.raises(ConfigError, match=r"the run finished \(eval.json is there\)"):
        resume_offline(tmp_path / "cut")


def test_a_resumed_run_picks_up_a_periodic_checkpoint_after_a_hard_stop(
    pendulum_id, tmp_path, monkeypatch
):
    with monkeypatch.context() as m:
        _sigint_at_update(m, call=25, times=2)  # the second SIGINT stops at once
        with pytest.raises(KeyboardInterrupt) as stop:
            train_offline(pendulum_id, algo="iql", out=tmp_path / "cut", **RUN)
        assert not isinstance(stop.value, StopRequested)
    saved = torch.load(tmp_path / "cut" / "checkpoint.pt", weights_only=False)
    assert saved["num_updates"] == 20  # the last periodic checkpoint
    resume_offline(tmp_path / "cut")
    whole = train_offline(pendulum_id, algo="iql", out=tmp_path / "whole", **RUN)
    rows = (tmp_path / "cut" / "metrics.jsonl").read_text().splitlines()
    assert [json.loads(r)["step"] for r in rows] == [5, 10, 15, 20, 25, 30]
    assert rows == (tmp_path / "whole" / "metrics.jsonl").read_text().splitlines()
    evaluated = json.loads((tmp_path / "cut" / "eval.json").read_text())
    assert evaluated["eval/return_true"] == whole["eval/return_true"]


def test_resume_refuses_what_it_cannot_continue(pendulum_id, tmp_path, monkeypatch):
    with pytest.raises(ConfigError, match=r"expected the folder of an offline run"):
        resume_offline(tmp_path / "none")

    def stop(*args, **kwargs):
        raise KeyboardInterrupt

    with monkeypatch.context() as m:  # stopped while the reward model was fitted
        m.setattr(offline_train, "fit_reward", stop)
        with pytest.raises(KeyboardInterrupt):
            train_offline(pendulum_id, algo="star", out=tmp_path / "early", **RUN)
    # (its config.json is written once the agent is built, so this folder holds none)
    with pytest.raises(ConfigError, match=r"expected the folder of an offline run"):
        resume_offline(tmp_path / "early")
    with monkeypatch.context() as m:
        _sigint_at_update(m, call=3, times=2)
        with pytest.raises(KeyboardInterrupt):
            train_offline(pendulum_id, algo="bc", out=tmp_path / "first", **RUN)
    with pytest.raises(ConfigError, match=r"stopped before its first checkpoint \(every 10"):
        resume_offline(tmp_path / "first")

    rng = np.random.default_rng(0)
    ds = from_arrays(rng.normal(size=(400, 3)), rng.uniform(-2, 2, (400, 1)),
                     rng.normal(size=400), np.zeros(400, bool), np.arange(400) % 200 == 199,
                     env="Pendulum-v1")  # fmt: skip
    with monkeypatch.context() as m:
        _sigint_at_update(m, call=12)
        with pytest.raises(StopRequested):
            train_offline(ds, algo="iql", out=tmp_path / "arrays", **RUN)
    with pytest.raises(ConfigError, match=r"in-memory data .* pass the same dataset"):
        resume_offline(tmp_path / "arrays")
    with pytest.raises(ConfigError, match=r"is not the one the run learns from"):
        resume_offline(tmp_path / "arrays", dataset=pendulum_id)
    resume_offline(tmp_path / "arrays", dataset=ds)
    assert (tmp_path / "arrays" / "eval.json").exists()


def test_bad_counts_are_refused_before_anything_is_written(pendulum_id, tmp_path):
    for name, value in (("steps", 0), ("checkpoint_every", -1), ("log_every", 2.5)):
        with pytest.raises(ConfigError, match=rf"{name}={value!r}: expected an int >= "):
            train_offline(pendulum_id, algo="iql", out=tmp_path / "x", **{**RUN, name: value})
    assert not (tmp_path / "x").exists()


def test_cli_ctrl_c_names_the_checkpoint_and_resume_continues(
    pendulum_id, tmp_path, monkeypatch, capsys
):
    out = str(tmp_path / "cli")
    argv = ["train-offline", "--dataset", pendulum_id, "--algo", "iql", "--steps", "20",
            "--batch-size", "16", "--eval-episodes", "1",
            "--checkpoint-every", "5", "--no-progress", "--out", out]  # fmt: skip
    with monkeypatch.context() as m:
        _sigint_at_update(m, call=8)
        assert main(argv) == 130
    err = capsys.readouterr().err
    assert f"holds a checkpoint at step 8; `pbrl-gym train-offline --resume {out}`" in err
    assert main(["train-offline", "--resume", out, "--steps", "40", "--seed", "3"]) == 2
    err = capsys.readouterr().err
    assert "continues the run with the settings it started with; expected no --steps, --seed" in err
    assert main(["train-offline", "--resume", out, "--no-progress"]) == 0
    assert "eval/return_true" in capsys.readouterr().out
    rows = (tmp_path / "cli" / "metrics.jsonl").read_text().splitlines()
    assert json.loads(rows[-1])["step"] == 20
    config = json.loads((tmp_path / "cli" / "config.json").read_text())
    assert (config["checkpoint_every"], config["device"]) == (5, "cpu")
    assert main(["train-offline", "--steps", "3"]) == 2
    assert "expected --dataset MINARI_ID_OR_PATH (or --resume DIR)" in capsys.readouterr().err


def test_a_stop_asked_during_the_save_before_the_evaluation_stops_there(
    pendulum_id, tmp_path, monkeypatch
):
    real, signalled = offline_loop._save_progress, []

    def save(phase, *args):
        real(phase, *args)
        if phase.agent.num_updates == phase.steps and not signalled:
            signalled.append(1)
            signal.raise_signal(signal.SIGINT)

    with monkeypatch.context() as m:
        m.setattr(offline_loop, "_save_progress", save)
        with pytest.raises(StopRequested):
            train_offline(pendulum_id, algo="iql", out=tmp_path / "cut", **RUN)
    assert not (tmp_path / "cut" / "eval.json").exists()
    resumed = resume_offline(tmp_path / "cut")  # evaluates, no step left
    whole = train_offline(pendulum_id, algo="iql", out=tmp_path / "whole", **RUN)
    assert resumed["eval/return_true"] == whole["eval/return_true"]


def test_a_stop_after_the_evaluation_leaves_a_finished_run(pendulum_id, tmp_path, monkeypatch):
    real = offline_loop.save_atomic

    def save(state, path):
        if "resume" not in state:  # the final checkpoint, after eval.json
            raise KeyboardInterrupt
        real(state, path)

    with monkeypatch.context() as m:
        m.setattr(offline_loop, "save_atomic", save)
        with pytest.raises(KeyboardInterrupt):
            train_offline(pendulum_id, algo="iql", out=tmp_path / "run", **RUN)
    assert (tmp_path / "run" / "eval.json").exists()
    assert OfflineAgent.load_policy(tmp_path / "run" / "checkpoint.pt").num_updates == 30
    with pytest.raises(ConfigError, match=r"the run finished"):
        resume_offline(tmp_path / "run")


def test_resume_refuses_a_metrics_file_shorter_than_its_checkpoint_says(
    pendulum_id, tmp_path, monkeypatch
):
    with monkeypatch.context() as m:
        _sigint_at_update(m, call=12)
        with pytest.raises(StopRequested):
            train_offline(pendulum_id, algo="iql", out=tmp_path / "cut", **RUN)
    (tmp_path / "cut" / "metrics.jsonl").write_text("")
    with pytest.raises(ConfigError, match=r"metrics.jsonl is shorter than the \d+ bytes"):
        resume_offline(tmp_path / "cut")
