from __future__ import annotations

import contextlib
import os
import shutil
import signal
import sqlite3
import subprocess
import sys
import textwrap
import threading

import gymnasium as gym
import numpy as np
import pytest

from pbrl_gym import PreferenceEnv, ScriptedTeacher, StoreError
from pbrl_gym.errors import FeedbackNotSavedError

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

CHILD = textwrap.dedent(
    """
    import sys, gymnasium as gym
    from pbrl_gym import PreferenceEnv, ScriptedTeacher
    env = PreferenceEnv(gym.make("Pendulum-v1"), segment_length=5, reward_updates=1,
                        store=sys.argv[1], seed=0)
    teacher = ScriptedTeacher()
    env.reset(seed=0)
    for _ in range(60):
        env.step(env.action_space.sample())
    rounds = int(sys.argv[2])
    i = 0
    while rounds < 0 or i < rounds:
        batch = env.query(2, sampler="uniform")
        env.give_feedback(batch, teacher.label(batch), teacher="scripted")
        print("ack", env.num_feedback, flush=True)
        i += 1
    """
)


def child(path, rounds):
    return subprocess.Popen(
        [sys.executable, "-c", CHILD, str(path), str(rounds)],
        stdout=subprocess.PIPE,
        text=True,
        cwd=ROOT,
    )


def test_pairs_survive_across_processes(tmp_path):
    path = tmp_path / "prefs.sqlite"
    proc = child(path, 3)
    out, _ = proc.communicate(timeout=120)
    assert proc.returncode == 0 and "ack 6" in out
    env = PreferenceEnv(gym.make("Pendulum-v1"), segment_length=5, reward_updates=1, store=path)
    assert env.num_feedback == 6
    data = env.preference_data()
    assert data.obs0.shape == (6, 5, 3) and set(np.unique(data.labels)) <= {0.0, 0.5, 1.0}
    # New pairs get new ids, never one that was acknowledged.
    env.reset(seed=1)
    for _ in range(20):
        env.step(env.action_space.sample())
    b = env.query(2)
    assert not set(b.ids.tolist()) & set(data.ids.tolist())


def test_nothing_acknowledged_is_lost_after_sigkill(tmp_path):
    path = tmp_path / "prefs.sqlite"
    proc = child(path, -1)
    acked = 0
    for line in proc.stdout:
        acked = int(line.split()[1])
        if acked >= 10:
            break
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    env = PreferenceEnv(gym.make("Pendulum-v1"), segment_length=5, reward_updates=1, store=path)
    assert env.num_feedback >= acked


def test_teacher_name_and_time_are_recorded(tmp_path):
    path = tmp_path / "p.sqlite"
    env = PreferenceEnv(
        gym.make("Pendulum-v1"),
        segment_length=5,
        reward_updates=1,
        store=path,
        teacher=ScriptedTeacher(),
        seed=0,
    )
    env.reset(seed=0)
    for _ in range(30):
        env.step(env.action_space.sample())
    env.request_feedback(3)
    stored = env.session.store.load()
    assert len(stored) == 3 and stored.teachers[0].startswith("scripted(")
    assert (stored.times > 1e9).all()


def test_store_of_other_spaces_is_refused(tmp_path):
    path = tmp_path / "p.sqlite"
    PreferenceEnv(gym.make("Pendulum-v1"), segment_length=5, store=path)
    with pytest.raises(StoreError, match=r"(?s)signature: store has .*Box.*env has .*Discrete"):
        PreferenceEnv(gym.make("CartPole-v1"), segment_length=5, store=path)
    with pytest.raises(StoreError, match="segment_length: store has '5', env has '7'"):
        PreferenceEnv(gym.make("Pendulum-v1"), segment_length=7, store=path)


WRITER = textwrap.dedent(
    """
    import sys, gymnasium as gym
    from pbrl_gym import PreferenceEnv, ScriptedTeacher
    env = PreferenceEnv(gym.make("Pendulum-v1"), segment_length=5, reward_updates=1,
                        store=sys.argv[1], seed=int(sys.argv[2]))
    teacher = ScriptedTeacher()
    env.reset(seed=int(sys.argv[2]))
    for _ in range(60):
        env.step(env.action_space.sample())
    print("ready", flush=True)
    sys.stdin.readline()  # both writers start labelling together
    acked = 0
    for _ in range(25):
        batch = env.query(2, sampler="uniform")
        acked += env.give_feedback(batch, teacher.label(batch), teacher="w" + sys.argv[2])
    print("acked", acked, flush=True)
    """
)


def test_two_processes_write_one_store_at_once_and_keep_every_label(tmp_path):
    path = tmp_path / "shared.sqlite"
    procs = [
        subprocess.Popen([sys.executable, "-c", WRITER, str(path), str(seed)], cwd=ROOT,
                         stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        for seed in (1, 2)
    ]  # fmt: skip
    for p in procs:
        assert p.stdout.readline().strip() == "ready"
    for p in procs:
        p.stdin.write("go\n")
        p.stdin.flush()
    acked = []
    for p in procs:
        out, _ = p.communicate(timeout=120)
        assert p.returncode == 0, out
        acked.append(int(out.split()[-1]))
    assert acked == [50, 50]
    env = PreferenceEnv(gym.make("Pendulum-v1"), segment_length=5, reward_updates=1, store=path)
    data = env.preference_data()
    assert len(data) == 100 and len(set(data.ids.tolist())) == 100
    assert sorted(set(data.teachers)) == ["w1", "w2"]


def test_store_failures_are_store_errors_naming_the_file(tmp_path):
    garbage = tmp_path / "garbage.sqlite"
    garbage.write_bytes(b"this is not a database" * 100)
    with pytest.raises(StoreError, match=f"preference store {garbage}: cannot open it"):
        PreferenceEnv(gym.make("Pendulum-v1"), segment_length=5, store=garbage)
    env = PreferenceEnv(gym.make("Pendulum-v1"), segment_length=5, store=tmp_path / "s.sqlite")
    store = env.session.store
    env.close()
    with pytest.raises(StoreError, match="is closed; open a new PreferenceStore"):
        store.load()


def _labelled_store(path, n=3):
    env = PreferenceEnv(gym.make("Pendulum-v1"), segment_length=5, reward_updates=1,
                        store=path, teacher=ScriptedTeacher(), seed=0)  # fmt: skip
    env.reset(seed=0)
    for _ in range(30):
        env.step(env.action_space.sample())
    env.request_feedback(n)
    env.close()


READ_ONLY = textwrap.dedent(
    """
    import sys, gymnasium as gym
    from pbrl_gym import PreferenceEnv, StoreError
    from pbrl_gym.store import PreferenceStore
    folder, path = sys.argv[1], sys.argv[2]
    try:
        PreferenceEnv(gym.make("Pendulum-v1"), segment_length=5, store=folder + "/new.sqlite")
    except StoreError as exc:
        print("new:", exc)
    env = PreferenceEnv(gym.make("Pendulum-v1"), segment_length=5, reward_updates=1, store=path)
    print("restored", env.num_feedback, env.session.store.read_only)
    try:
        env.session.store.add(env.preference_data())
    except StoreError as exc:
        print("add:", exc)
    """
)


def test_a_read_only_store_restores_its_labels_and_refuses_new_ones(tmp_path):
    path = tmp_path / "ro.sqlite"
    _labelled_store(path)
    os.chmod(path, 0o444)
    os.chmod(tmp_path, 0o555)
    # Root ignores permission bits through two capabilities: the reader runs without them.
    prefix = []
    if os.geteuid() == 0:
        if shutil.which("setpriv") is None:
            pytest.skip("root needs util-linux's setpriv to drop CAP_DAC_OVERRIDE")
        prefix = ["setpriv", "--bounding-set", "-dac_override,-dac_read_search,-fowner"]
    try:
        out = subprocess.run(
            [*prefix, sys.executable, "-c", READ_ONLY, str(tmp_path), str(path)], cwd=ROOT,
            capture_output=True, text=True, timeout=120,
        )  # fmt: skip
    finally:
        os.chmod(tmp_path, 0o755)
        os.chmod(path, 0o644)
    assert out.returncode == 0, out.stderr
    assert "is not writable, so a new store cannot be created there" in out.stdout
    assert "restored 3 True" in out.stdout
    assert "is read-only (file or folder not writable)" in out.stdout


def test_read_only_mode_opens_a_store_even_where_the_process_could_write(tmp_path, monkeypatch):
    # As root every file is writable: check the read-only path by making os.access say no.
    from pbrl_gym.spaces import space_signature
    from pbrl_gym.store import PreferenceStore

    path = tmp_path / "ro.sqlite"
    _labelled_store(path)
    sig = space_signature(gym.make("Pendulum-v1").observation_space,
                          gym.make("Pendulum-v1").action_space)  # fmt: skip
    monkeypatch.setattr(os, "access", lambda p, mode: False)
    store = PreferenceStore(path, sig, 3, 1, 5)
    assert store.read_only and len(store.load()) == 3
    with pytest.raises(StoreError, match="is read-only"):
        store.add(store.load())


def test_a_damaged_store_is_refused_on_open(tmp_path):
    path = tmp_path / "d.sqlite"
    _labelled_store(path, n=5)
    data = bytearray(path.read_bytes())
    # Flip bytes inside the pair table's pages (past the schema in the first pages).
    for i in range(len(data) // 2, len(data) // 2 + 2000):
        data[i] ^= 0xFF
    path.write_bytes(bytes(data))
    with pytest.raises(StoreError, match=f"preference store {path}"):
        PreferenceEnv(gym.make("Pendulum-v1"), segment_length=5, store=path)


def test_stored_pairs_with_non_finite_values_are_skipped_with_a_warning(tmp_path):
    import sqlite3

    path = tmp_path / "nan.sqlite"
    _labelled_store(path, n=3)
    conn = sqlite3.connect(path)
    row = conn.execute("SELECT seq, obs0 FROM pairs ORDER BY seq LIMIT 1").fetchone()
    obs = np.frombuffer(row[1], np.float32).copy()
    obs[0] = np.nan
    conn.execute("UPDATE pairs SET obs0 = ? WHERE seq = ?", (obs.tobytes(), row[0]))
    conn.commit()
    conn.close()
    with pytest.warns(UserWarning, match="skipped 1 stored pair"):
        env = PreferenceEnv(gym.make("Pendulum-v1"), segment_length=5, reward_updates=1,
                            store=path)  # fmt: skip
    assert env.num_feedback == 2
    assert np.isfinite(env.reward_model.input_mean).all()


def test_a_schema_1_store_is_migrated_and_keeps_its_order(tmp_path, monkeypatch):
    import sqlite3

    path = tmp_path / "v1.sqlite"
    _labelled_store(path, n=4)
    want = PreferenceEnv(gym.make("Pendulum-v1"), segment_length=5, reward_updates=1,
                         store=path).preference_data()  # fmt: skip
    # Rewrite it as schema 1 wrote it: sequential ids as the primary key.
    conn = sqlite3.connect(path)
    cols = "created, teacher, label, seg0, seg1, obs0, act0, absorbing0, true0, obs1, act1, " \
           "absorbing1, true1"  # fmt: skip
    rows = conn.execute(f"SELECT {cols} FROM pairs ORDER BY seq").fetchall()
    conn.execute("DROP TABLE pairs")
    conn.execute(f"CREATE TABLE pairs (id INTEGER PRIMARY KEY, {cols.replace(',', ' ,')})")
    conn.executemany(f"INSERT INTO pairs VALUES ({', '.join('?' * 14)})",
                     [(i, *r) for i, r in enumerate(rows)])  # fmt: skip
    conn.execute("UPDATE meta SET value = '1' WHERE key = 'schema'")
    conn.commit()
    conn.close()
    with monkeypatch.context() as m:  # read-only: it cannot be upgraded, and says so
        m.setattr(os, "access", lambda p, mode: False)
        with pytest.raises(StoreError, match=r"\(schema 1\) and is read-only, so it cannot be"):
            PreferenceEnv(gym.make("Pendulum-v1"), segment_length=5, store=path)
    got = PreferenceEnv(gym.make("Pendulum-v1"), segment_length=5, reward_updates=1,
                        store=path).preference_data()  # fmt: skip
    np.testing.assert_array_equal(got.obs0, want.obs0)
    np.testing.assert_array_equal(got.ids, np.arange(4))


def test_a_reopened_store_resumes_the_label_budget_with_skipped_pairs_counted(tmp_path):
    class HalfSkips:
        name = "half"

        def label(self, batch):
            labels = ScriptedTeacher().label(batch)
            labels[::2] = np.nan
            return labels

    path = tmp_path / "budget.sqlite"
    env = PreferenceEnv(gym.make("Pendulum-v1"), segment_length=5, reward_updates=1,
                        store=path, teacher=HalfSkips(), max_feedback=10, seed=0)  # fmt: skip
    env.reset(seed=0)
    for _ in range(60):
        env.step(env.action_space.sample())
    env.request_feedback(10)
    assert (env.num_queries, env.num_feedback) == (10, 5)
    manual = env.query(3)
    env.give_feedback(manual, ScriptedTeacher().label(manual))  # by hand: not a round
    assert env.num_queries == 10
    env.close()
    again = PreferenceEnv(gym.make("Pendulum-v1"), segment_length=5, reward_updates=1,
                          store=path, teacher=HalfSkips(), max_feedback=10, seed=0)  # fmt: skip
    assert (again.num_queries, again.num_feedback) == (10, 8)  # as before closing
    again.reset(seed=1)
    for _ in range(30):
        again.step(again.action_space.sample())
    assert again.request_feedback() is None  # the budget was spent
    again.close()


def _stepped(path, seed=0, steps=60, env_id="Pendulum-v1", **kw):
    env = PreferenceEnv(gym.make(env_id), segment_length=5, reward_updates=1, store=path,
                        teacher=ScriptedTeacher(), seed=seed, **kw)  # fmt: skip
    env.reset(seed=seed)
    for _ in range(steps):
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            env.reset()
    return env


def test_an_env_made_in_one_thread_can_be_stepped_in_another(tmp_path):
    path = tmp_path / "threads.sqlite"
    env = PreferenceEnv(gym.make("Pendulum-v1"), segment_length=5, teacher=ScriptedTeacher(),
                        feedback_every=20, queries_per_feedback=5, max_feedback=10,
                        reward_updates=1, store=path, seed=0)  # fmt: skip
    errors = []

    def train():
        try:
            env.reset(seed=0)
            for _ in range(60):
                env.step(env.action_space.sample())
        except Exception as exc:  # noqa: BLE001 - reported below
            errors.append(exc)

    worker = threading.Thread(target=train)
    worker.start()
    worker.join(timeout=120)
    assert errors == [] and (env.num_queries, env.num_feedback) == (10, 10)
    env.close()
    again = PreferenceEnv(gym.make("Pendulum-v1"), segment_length=5, reward_updates=1, store=path)
    assert (again.num_queries, again.num_feedback) == (10, 10)


def test_a_failed_store_write_keeps_the_labels_and_spends_no_budget(tmp_path):
    path = tmp_path / "fails.sqlite"
    env = _stepped(path, queries_per_feedback=4)
    with contextlib.closing(sqlite3.connect(path)) as other:  # every insert now fails
        other.execute("CREATE TRIGGER refuse BEFORE INSERT ON pairs "
                      "BEGIN SELECT RAISE(ABORT, 'the disk is full'); END")  # fmt: skip
        other.commit()
    with pytest.raises(FeedbackNotSavedError, match="the disk is full") as caught:
        env.request_feedback()
    err = caught.value
    assert isinstance(err, StoreError) and (env.num_queries, env.num_feedback) == (0, 0)
    assert len(err.batch) == 4 and err.labels.shape == (4,) and err.teachers.startswith("scripted")
    assert env.session.store.recorded_queries() == 0  # the count rolled back with the pairs
    with contextlib.closing(sqlite3.connect(path)) as other:
        other.execute("DROP TRIGGER refuse")
        other.commit()
    assert env.give_feedback(err.batch, err.labels, err.teachers) == 4  # given again
    assert (env.num_queries, env.num_feedback) == (4, 4)  # and the round's budget spent now
    env.close()
    again = PreferenceEnv(gym.make("Pendulum-v1"), segment_length=5, reward_updates=1, store=path)
    assert (again.num_queries, again.num_feedback) == (4, 4)


def test_numpy_print_options_do_not_change_which_store_an_env_opens(tmp_path):
    from pbrl_gym.spaces import space_signature
    from pbrl_gym.store import PreferenceStore

    path = tmp_path / "cartpole.sqlite"  # CartPole: a Box of non-uniform bounds
    env = _stepped(path, env_id="CartPole-v1")
    env.request_feedback(3)
    state = env.state_dict()
    env.close()
    with np.printoptions(precision=3):
        again = PreferenceEnv(gym.make("CartPole-v1"), segment_length=5, reward_updates=1,
                              store=path)  # fmt: skip
    assert again.num_feedback == 3
    again.load_state_dict(state)  # a checkpoint, likewise
    # Stores and checkpoints written with the repr-based signature of earlier versions open.
    space = gym.make("CartPole-v1")
    old = f"observation_space={space.observation_space!r}; action_space={space.action_space!r}"
    assert old != space_signature(space.observation_space, space.action_space)
    PreferenceStore(tmp_path / "old.sqlite", old, 4, 2, 5).close()
    with np.printoptions(precision=3):
        made_now = PreferenceEnv(gym.make("CartPole-v1"), segment_length=5, reward_updates=1,
                                 store=tmp_path / "old.sqlite")  # fmt: skip
        made_now.load_state_dict({**state, "spaces": old})
    assert made_now.num_feedback == 3
    with pytest.raises(StoreError, match="was saved from an env with"):
        made_now.load_state_dict({**state, "spaces": old.replace("4.8", "4.9")})


def test_wrappers_sharing_a_store_add_up_the_label_budget(tmp_path):
    path = tmp_path / "shared.sqlite"
    a, b = _stepped(path, seed=0, max_feedback=10), _stepped(path, seed=1, max_feedback=10)
    a.request_feedback(10)
    b.request_feedback(5)
    a.close()
    b.close()
    c = _stepped(path, seed=2, steps=30, max_feedback=10)
    assert (c.num_queries, c.num_feedback) == (15, 15)
    assert c.request_feedback() is None  # the budget is spent: no more pairs asked


def test_an_sqlite_file_of_another_program_is_refused_and_left_unchanged(tmp_path):
    path = tmp_path / "app.db"
    with contextlib.closing(sqlite3.connect(path)) as db:
        db.execute("CREATE TABLE users (name TEXT)")
        db.execute("INSERT INTO users VALUES ('ana')")
        db.commit()
    with pytest.raises(StoreError, match=r"is an SQLite file of another kind \(tables: users;"):
        PreferenceEnv(gym.make("Pendulum-v1"), segment_length=5, store=path)
    with contextlib.closing(sqlite3.connect(path)) as db:
        tables = [r[0] for r in db.execute("SELECT name FROM sqlite_master")]
        assert tables == ["users"]
        assert db.execute("PRAGMA journal_mode").fetchone()[0] == "delete"
    empty = tmp_path / "empty.sqlite"  # an empty file (tempfile.mkstemp's) becomes a store
    empty.touch()
    assert PreferenceEnv(gym.make("Pendulum-v1"), segment_length=5, store=empty).num_feedback == 0


def test_loading_a_checkpoint_keeps_the_labels_the_store_took_after_it(tmp_path):
    path = tmp_path / "prefs.sqlite"
    env = _stepped(path)
    env.request_feedback(4)
    env.save(tmp_path / "prefs.pt")
    env.request_feedback(4)  # committed after the checkpoint
    stored = env.preference_data().ids
    env.close()
    again = PreferenceEnv(gym.make("Pendulum-v1"), segment_length=5, reward_updates=1,
                          store=path, seed=1)  # fmt: skip
    again.load(tmp_path / "prefs.pt")
    assert (again.num_queries, again.num_feedback) == (8, 8)
    assert set(again.preference_data().ids.tolist()) == set(stored.tolist())
    assert again.train_reward()["num_feedback"] == 8.0
    plain = PreferenceEnv(gym.make("Pendulum-v1"), segment_length=5, seed=1)  # no store
    plain.load(tmp_path / "prefs.pt")
    assert (plain.num_queries, plain.num_feedback) == (4, 4)  # the checkpoint as it was
