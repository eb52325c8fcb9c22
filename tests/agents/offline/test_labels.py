from __future__ import annotations

import json
import pickle

import numpy as np
import pytest

from agents.offline.data import from_arrays, load_minari
from agents.offline.labels import (
    load_jsonl,
    load_labels,
    load_pt_labels,
    open_store,
    save_jsonl,
    scripted_pairs,
    segment_starts,
    store_pairs,
)
from pbrl_gym.errors import ConfigError, FeedbackError, StoreError
from pbrl_gym.teachers import ScriptedTeacher


@pytest.fixture(scope="module")
def ds(pendulum_id):
    return load_minari(pendulum_id)


def test_segment_starts_stay_inside_episodes(ds):
    starts = segment_starts(ds, 100)
    assert len(starts) == 6 * 101
    assert starts.min() == 0 and starts.max() == 1000 + 100
    # no segment crosses an episode end
    episode = np.searchsorted(ds.episode_starts, starts, side="right")
    assert (np.searchsorted(ds.episode_starts, starts + 99, side="right") == episode).all()


def test_segment_longer_than_every_episode_is_refused(ds):
    with pytest.raises(ConfigError, match=r"segment_length=201 is longer than every episode .*"
                       r"longest 200 steps.*segment_length <= 200"):  # fmt: skip
        segment_starts(ds, 201)


def test_scripted_rational_teacher_prefers_higher_dataset_return(ds):
    pairs = scripted_pairs(ds, 50, ScriptedTeacher(), segment_length=100, seed=3)
    steps = np.arange(100)
    r0 = ds.rewards[pairs.starts0[:, None] + steps].sum(1)
    r1 = ds.rewards[pairs.starts1[:, None] + steps].sum(1)
    assert len(pairs) == 50 and pairs.segment_length == 100
    np.testing.assert_array_equal(pairs.labels, np.where(r1 > r0, 1.0, 0.0))
    again = scripted_pairs(ds, 50, ScriptedTeacher(), segment_length=100, seed=3)
    np.testing.assert_array_equal(again.starts0, pairs.starts0)


def test_scripted_pairs_are_distinct_and_never_of_a_segment_with_itself(ds):
    pairs = scripted_pairs(ds, 15, ScriptedTeacher(), segment_length=200, seed=0)
    # 200-step segments: one per episode, 6 segments, 15 distinct pairs, all of them drawn
    keys = {
        tuple(sorted(p)) for p in zip(pairs.starts0.tolist(), pairs.starts1.tolist(), strict=True)
    }
    assert len(keys) == 15 and (pairs.starts0 != pairs.starts1).all()
    with pytest.raises(
        ConfigError,
        match=r"num_pairs=16; expected at most 15, the distinct "
        r"pairs of the dataset's 6 segments of 200 steps",
    ):
        scripted_pairs(ds, 16, ScriptedTeacher(), segment_length=200, seed=0)


def _write_pt(folder, first, second, labels, name="num3_q100", protocol=None):
    folder.mkdir(parents=True, exist_ok=True)
    dump = lambda x: pickle.dumps(x, protocol=protocol)  # noqa: E731
    (folder / f"indices_{name}").write_bytes(dump(np.asarray(first, np.int32)))
    (folder / f"indices_2_{name}").write_bytes(dump(np.asarray(second, np.int32)))
    (folder / "label_human").write_bytes(dump(list(labels)))


@pytest.mark.parametrize("protocol", [2, 3, 4, 5])
def test_pt_files_of_every_pickle_protocol_are_read(ds, tmp_path, protocol):
    _write_pt(tmp_path / "pt", [0, 250], [300, 700], [1, 0], name="num2_q100", protocol=protocol)
    assert load_pt_labels(tmp_path / "pt", ds, 100).labels.tolist() == [1.0, 0.0]


def test_pt_label_import_maps_labels_and_reads_the_last_ones(ds, tmp_path):
    # label_human may hold more labels than indices: PT reads the last num_query of them
    _write_pt(tmp_path / "pt", [0, 250, 1000], [300, 700, 1100], [1, 1, 0, -1])
    pairs = load_pt_labels(tmp_path / "pt", ds, segment_length=100)
    assert pairs.starts0.tolist() == [0, 250, 1000]
    assert pairs.starts1.tolist() == [300, 700, 1100]
    assert pairs.labels.tolist() == [1.0, 0.0, 0.5]  # 0: first preferred, -1: equal
    assert pairs.teacher == "human(pt:pt)"
    assert load_labels(tmp_path / "pt", ds, 100).labels.tolist() == [1.0, 0.0, 0.5]


def test_pt_labels_for_another_dataset_are_refused(ds, tmp_path):
    _write_pt(tmp_path / "far", [0, 5000, 10], [300, 20, 1150], [0, 1, 0])
    with pytest.raises(
        FeedbackError,
        match=r"does not fit dataset 'test/pendulum/small-v0' "
        r"\(1200 transitions, 6 episodes\): 1 first segments of 100 steps fall "
        r"outside it and 0 cross an episode end \(pair 1 starts at 5000\)",
    ):
        load_pt_labels(tmp_path / "far", ds, 100)
    _write_pt(tmp_path / "cross", [0, 150, 10], [300, 20, 500], [0, 1, 0])
    with pytest.raises(FeedbackError, match=r"0 first segments .* and 1 cross an episode end"):
        load_pt_labels(tmp_path / "cross", ds, 100)


def test_pt_label_lengths_and_values_are_checked(ds, tmp_path):
    _write_pt(tmp_path / "short", [0, 1, 2], [3, 4, 5], [0, 1])
    with pytest.raises(FeedbackError, match="expected at least 3 labels .* got 2"):
        load_pt_labels(tmp_path / "short", ds, 100)
    _write_pt(tmp_path / "vals", [0, 1, 2], [3, 4, 5], [0, 2, 1])
    with pytest.raises(FeedbackError, match=r"expected labels 0, 1 or -1 \(equal\); got \[2\]"):
        load_pt_labels(tmp_path / "vals", ds, 100)
    _write_pt(tmp_path / "len", [0, 1, 2], [3, 4, 5], [0, 0, 1])
    with pytest.raises(FeedbackError, match="holds queries of 100 steps; got segment_length=50"):
        load_pt_labels(tmp_path / "len", ds, 50)
    (tmp_path / "empty").mkdir()
    with pytest.raises(FileNotFoundError, match="expected indices_num\\*, indices_2_num\\*"):
        load_pt_labels(tmp_path / "empty", ds, 100)


def test_pt_files_may_only_hold_arrays(ds, tmp_path):
    _write_pt(tmp_path / "evil", [0], [3], [0], name="num1")
    (tmp_path / "evil" / "label_human").write_bytes(pickle.dumps(ConfigError("x")))
    expected = r"label_human.: expected a pickled list .*references pbrl_gym.errors.ConfigError"
    with pytest.raises(FeedbackError, match=expected):
        load_pt_labels(tmp_path / "evil", ds, 100)


def test_jsonl_round_trip_and_dataset_check(ds, tmp_path):
    pairs = scripted_pairs(ds, 7, ScriptedTeacher(), segment_length=40, seed=0)
    save_jsonl(pairs, tmp_path / "l.jsonl")
    back = load_jsonl(tmp_path / "l.jsonl", ds)
    np.testing.assert_array_equal(back.starts0, pairs.starts0)
    np.testing.assert_array_equal(back.labels, pairs.labels)
    assert back.segment_length == 40 and back.teacher == pairs.teacher
    other = from_arrays(np.zeros((300, 3)), np.zeros((300, 1)), np.zeros(300), np.zeros(300),
                        np.zeros(300), env="Pendulum-v1", dataset_id="mine")  # fmt: skip
    with pytest.raises(
        FeedbackError,
        match=r"made for dataset\(s\) \[\('test/pendulum/small-v0'"
        r", 1200\)\] \(id, transitions\); got dataset \('mine', 300\)",
    ):
        load_jsonl(tmp_path / "l.jsonl", other)
    rows = (tmp_path / "l.jsonl").read_text().splitlines()
    bad = json.loads(rows[0]) | {"start0": 1190}
    (tmp_path / "bad.jsonl").write_text(json.dumps(bad) + "\n")
    with pytest.raises(FeedbackError, match="1 first segments of 40 steps fall outside it"):
        load_jsonl(tmp_path / "bad.jsonl", ds)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("not json\n", r"line 1: expected one JSON object per line .*got 'not json'"),
        ("[1, 2]\n", r"line 1: expected a JSON object; got list"),
        ('{"dataset": "d"}\n', r"line 1: expected the fields .*\['label', 'num_transitions'"),
        (None, r"line 2: expected start0 of type int; got '5'"),
        (None, r"line 2: expected label of type int or float; got true"),
    ],
)
def test_malformed_jsonl_lines_are_named(ds, tmp_path, text, message):
    if text is None:  # a good first line, then a row with one wrong type
        good = {"dataset": "x", "num_transitions": 1, "segment_length": 5, "start0": 0,
                "start1": 1, "label": 1.0}  # fmt: skip
        bad = good | ({"start0": "5"} if "start0" in message else {"label": True})
        text = json.dumps(good) + "\n" + json.dumps(bad) + "\n"
        message = message.replace("true", "True")
    (tmp_path / "m.jsonl").write_text(text)
    with pytest.raises(FeedbackError, match=message):
        load_labels(tmp_path / "m.jsonl", ds)


def test_pt_files_that_are_not_pickles_are_named(ds, tmp_path):
    _write_pt(tmp_path / "junk", [0], [3], [0], name="num1")
    (tmp_path / "junk" / "indices_num1").write_bytes(b"this is not a pickle")
    with pytest.raises(FeedbackError, match=r"indices_num1': expected a pickled list or NumPy"):
        load_pt_labels(tmp_path / "junk", ds, 100)
    (tmp_path / "junk" / "indices_num1").write_bytes(pickle.dumps(["a", "b"]))
    with pytest.raises(FeedbackError, match=r"indices_num1': expected numbers; got .*<U1"):
        load_pt_labels(tmp_path / "junk", ds, 100)


def test_labels_go_to_the_sqlite_store(ds, tmp_path):
    pairs = scripted_pairs(ds, 5, ScriptedTeacher(), segment_length=20, seed=1)
    store = open_store(tmp_path / "p.sqlite", ds, 20)
    store_pairs(store, ds, pairs)
    store_pairs(store, ds, pairs)  # appended with fresh ids
    got = store.load()
    store.close()
    assert len(got) == 10 and len(set(got.ids.tolist())) == 10  # fresh ids for the second add
    assert (
        got.teachers[0] == pairs.teacher and got.segment_ids0[:5].tolist() == pairs.starts0.tolist()
    )
    np.testing.assert_array_equal(got.labels[:5], pairs.labels)
    np.testing.assert_allclose(
        got.true_rewards0[0], ds.rewards[pairs.starts0[0] : pairs.starts0[0] + 20]
    )
    np.testing.assert_allclose(
        got.obs1[2], ds.observations[pairs.starts1[2] : pairs.starts1[2] + 20]
    )
    with pytest.raises(StoreError, match="segment_length: store has '20', env has '30'"):
        open_store(tmp_path / "p.sqlite", ds, 30)


def test_check_fits_counts_mismatched_files(ds):
    from agents.offline.labels import check_fits

    with pytest.raises(FeedbackError, match="got 2, 3 and 3"):
        check_fits(ds, np.zeros(2), np.zeros(3), np.zeros(3), 10, "x")
