from __future__ import annotations

import json

import numpy as np
import pytest

import agents.offline.train as offline_train
from agents.offline import OfflineConfig, load_minari, train_offline
from agents.offline.labels import load_jsonl, open_store
from pbrl_gym import PreferenceConfig
from pbrl_gym.cli import main
from pbrl_gym.errors import ConfigError

TINY = OfflineConfig(hidden_sizes=(16,), batch_size=32)
RTINY = PreferenceConfig(ensemble_size=2, reward_hidden_sizes=(16,), reward_updates=5)


def test_train_offline_writes_labels_store_and_evaluation(pendulum_id, tmp_path):
    out = train_offline(pendulum_id, algo="star", feedback=12, steps=4, segment_length=50,
                        out=tmp_path / "run", agent_config=TINY, reward_config=RTINY,
                        eval_episodes=2)  # fmt: skip
    assert out["reward/pairs"] == 12.0 and out["eval/length"] == 200.0
    # normalised with the dataset's reference scores
    expected = 100 * (out["eval/return_true"] + 1250.0) / 1100.0
    assert abs(out["eval/normalized_score"] - expected) < 1e-6
    files = {p.name for p in (tmp_path / "run").iterdir()}
    assert {"config.json", "metrics.jsonl", "checkpoint.pt", "eval.json"} <= files
    assert {"prefs.sqlite", "labels.jsonl"} <= files
    ds = load_minari(pendulum_id)
    store = open_store(tmp_path / "run" / "prefs.sqlite", ds, 50)
    assert len(store.load()) == 12
    store.close()
    assert len(load_jsonl(tmp_path / "run" / "labels.jsonl", ds)) == 12
    config = json.loads((tmp_path / "run" / "config.json").read_text())
    assert config["algo"] == "star" and config["dataset"] == pendulum_id
    # A second run into the same folder would mix two runs' labels: refused, or replaced whole.
    again = dict(algo="star", feedback=5, steps=1, segment_length=50, out=tmp_path / "run",
                 agent_config=TINY, reward_config=RTINY, eval_episodes=0)  # fmt: skip
    with pytest.raises(ConfigError, match=r"holds an earlier run \(config.json, metrics.jsonl"):
        train_offline(pendulum_id, **again)
    train_offline(pendulum_id, **again, overwrite=True)
    store = open_store(tmp_path / "run" / "prefs.sqlite", ds, 50)
    assert len(store.load()) == 5 == len(load_jsonl(tmp_path / "run" / "labels.jsonl", ds))
    store.close()
    (tmp_path / "afile").write_text("")
    with pytest.raises(ConfigError, match=r"expected a folder; it is a file"):
        train_offline(pendulum_id, **{**again, "out": tmp_path / "afile"})


def test_file_labels_are_read_whole_or_limited_by_feedback(pendulum_id, tmp_path):
    kwargs = {"agent_config": TINY, "reward_config": RTINY, "eval_episodes": 0}
    train_offline(pendulum_id, algo="mr", feedback=10, steps=1, segment_length=50,
                  out=tmp_path / "a", **kwargs)  # fmt: skip
    labels = tmp_path / "a" / "labels.jsonl"
    out = train_offline(pendulum_id, algo="mr", labels=labels, feedback=6, steps=1, **kwargs)
    assert (out["reward/pairs"], out["reward/pairs_held"]) == (6.0, 10.0)
    # By default every pair of the file; the run records the file's segment length (50), not
    # the default 100 it never used.
    out = train_offline(pendulum_id, algo="mr", labels=labels, steps=1, out=tmp_path / "b",
                        **kwargs)  # fmt: skip
    assert out["reward/pairs"] == 10.0
    config = json.loads((tmp_path / "b" / "config.json").read_text())
    assert (config["segment_length"], config["pairs"]) == (50, 10)


def test_overwrite_never_removes_the_labels_it_reads_or_a_users_files(pendulum_id, tmp_path):
    kwargs = {"agent_config": TINY, "reward_config": RTINY, "eval_episodes": 0, "steps": 1}
    train_offline(pendulum_id, algo="star", feedback=8, segment_length=50, out=tmp_path / "a",
                  **kwargs)  # fmt: skip
    labels = tmp_path / "a" / "labels.jsonl"
    (tmp_path / "a" / "labels.jsonl.human").write_text(labels.read_text())  # the user's copy
    before = labels.read_text()
    with pytest.raises(
        ConfigError,
        match=r"labels='.*labels.jsonl' lies in out='.*a', whose "
        r"earlier run overwrite=True .* would remove",
    ):
        train_offline(pendulum_id, algo="star", labels=labels, out=tmp_path / "a",
                      overwrite=True, **kwargs)  # fmt: skip
    assert labels.read_text() == before
    train_offline(pendulum_id, algo="star", feedback=4, segment_length=50, out=tmp_path / "a",
                  overwrite=True, **kwargs)  # fmt: skip
    assert (tmp_path / "a" / "labels.jsonl.human").read_text() == before  # left alone


def test_true_reward_algos_need_no_labels(pendulum_id):
    for algo in ("iql", "td3bc", "bc"):
        bar = _Bar()
        out = train_offline(pendulum_id, algo=algo, steps=2, agent_config=TINY, eval_episodes=1,
                            progress=bar)  # fmt: skip
        assert "reward/pairs" not in out and np.isfinite(out["eval/return_true"])
        assert bar.steps == [1, 1]  # the progress bar advances once per agent step


class _Bar:
    def __init__(self) -> None:
        self.steps: list[int] = []

    def update(self, n: int) -> None:
        self.steps.append(n)


def test_unknown_algo_is_refused(pendulum_id):
    with pytest.raises(ConfigError, match=r"algo='cql': expected one of \['bc', 'iql', 'mr'"):
        train_offline(pendulum_id, algo="cql")


def test_cli_train_offline_and_its_errors(pendulum_id, tmp_path, capsys):
    rc = main(["train-offline", "--dataset", pendulum_id, "--algo", "iql", "--steps", "3",
               "--batch-size", "16", "--eval-episodes", "1",
               "--out", str(tmp_path / "cli")])  # fmt: skip
    assert rc == 0
    assert "eval/return_true" in capsys.readouterr().out
    assert (tmp_path / "cli" / "checkpoint.pt").exists()
    rc = main(["train-offline", "--dataset", pendulum_id, "--segment-length", "500",
               "--steps", "1", "--out", str(tmp_path / "bad")])  # fmt: skip
    assert rc == 2
    assert "segment_length=500 is longer than every episode" in capsys.readouterr().err
    rc = main(["train-offline", "--dataset", "no/such/set-v0", "--out", str(tmp_path / "x")])
    assert rc == 2 and "no local Minari dataset" in capsys.readouterr().err


def test_cli_reward_flags_reach_the_reward_model_and_are_refused_where_unused(
    pendulum_id, tmp_path, capsys, monkeypatch
):
    rc = main(["train-offline", "--dataset", pendulum_id, "--algo", "star", "--steps", "2",
               "--feedback", "8", "--segment-length", "50", "--batch-size", "16",
               "--eval-episodes", "0", "--margin", "0.0",
               "--ensemble-size", "2", "--reward-hidden-sizes", "16", "8",
               "--reward-updates", "3", "--out", str(tmp_path / "r")])  # fmt: skip
    assert rc == 0, capsys.readouterr().err
    reward = json.loads((tmp_path / "r" / "config.json").read_text())["reward_config"]
    assert (reward["margin"], reward["ensemble_size"], reward["reward_updates"]) == (0.0, 2, 3)
    assert reward["reward_hidden_sizes"] == [16, 8] and reward["reward_lr"] == 3e-4
    capsys.readouterr()
    # The model itself was trained with them; MR at margin 0 (the default config has 0.05).
    fitted = []
    real_fit = offline_train.fit_reward
    monkeypatch.setattr(offline_train, "fit_reward",
                        lambda *a, **k: fitted.append(a[2]) or real_fit(*a, **k))  # fmt: skip
    rc = main(["train-offline", "--dataset", pendulum_id, "--algo", "mr", "--steps", "2",
               "--feedback", "8", "--segment-length", "50", "--batch-size", "16",
               "--eval-episodes", "0", "--ensemble-size", "2", "--reward-updates", "3",
               "--out", str(tmp_path / "m")])  # fmt: skip
    assert rc == 0, capsys.readouterr().err
    (used,) = fitted
    assert (used.margin, used.ensemble_size, used.reward_updates) == (0.0, 2, 3)
    saved = json.loads((tmp_path / "m" / "config.json").read_text())["reward_config"]
    assert saved["margin"] == 0.0 and saved["ensemble_size"] == 2
    capsys.readouterr()
    rc = main(["train-offline", "--dataset", pendulum_id, "--algo", "iql", "--margin", "0.1",
               "--out", str(tmp_path / "x")])  # fmt: skip
    assert rc == 2 and "--margin set the reward model, which only star" in capsys.readouterr().err
    rc = main(["train-offline", "--dataset", pendulum_id, "--algo", "mr", "--margin", "0.1",
               "--out", str(tmp_path / "y")])  # fmt: skip
    assert rc == 2 and "plain Bradley-Terry reward (margin 0)" in capsys.readouterr().err


def test_cli_collect_writes_a_minari_dataset_from_a_trained_agent(minari_root, tmp_path, capsys):
    run = tmp_path / "sac"
    assert main(["train", "--algo", "sac-true", "--env", "Pendulum-v1", "--steps", "20",
                 "--eval-episodes", "1", "--no-rerun", "--out", str(run)]) == 0  # fmt: skip
    capsys.readouterr()
    rc = main(["collect", "--checkpoint", str(run / "checkpoint.pt"), "--episodes", "2",
               "--noise", "0.5", "--out", "test/pendulum/sac-v0", "--ref-min-score", "-1250",
               "--ref-max-score", "-150"])  # fmt: skip
    assert rc == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["episodes"] == 2 and summary["steps"] == 400
    ds = load_minari("test/pendulum/sac-v0")
    assert ds.num_transitions == 400 and ds.ref_max_score == -150.0
    assert abs(ds.episode_returns().mean() - summary["mean_return"]) < 1e-3
    assert ds.make_env().spec.id == "Pendulum-v1"
