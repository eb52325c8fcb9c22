"""Preference pairs of an offline dataset's segments: scripted, imported, exported, stored.

A pair is two segments of ``T`` consecutive transitions, each inside one episode, named by the
flat dataset index of its first transition (:class:`agents.offline.data.OfflineDataset`'s
layout) and a label, the probability that segment 1 is preferred (pbrl-gym's convention).

Sources:

* :func:`scripted_pairs`: uniformly drawn segments labelled by any :class:`pbrl_gym.Teacher`
  on the dataset's rewards (e.g. the B-Pref :class:`~pbrl_gym.teachers.ScriptedTeacher`).
* :func:`load_pt_labels`: the human labels released with Preference Transformer (Kim et al.
  2023): a folder with ``indices_num{N}[_q{T}]`` and ``indices_2_num{N}[_q{T}]`` (pickled
  start indices of the first and second segments) and ``label_human`` (pickled ``0``: first
  preferred, ``1``: second preferred, ``-1``: equal). PT reads the last ``N`` labels.
* :func:`load_jsonl` / :func:`save_jsonl`: pbrl-gym's own export, one JSON object per pair
  carrying the dataset id and size it was made for.

Every import is checked against the dataset (:func:`check_fits`), since indices of a label
file only mean something for the exact dataset they were drawn from.

Example:
    >>> import numpy as np
    >>> from agents.offline.data import from_arrays
    >>> from pbrl_gym.teachers import ScriptedTeacher
    >>> ds = from_arrays(np.zeros((40, 3)), np.zeros((40, 1)), np.arange(40.0),
    ...                  np.zeros(40, bool), np.arange(40) % 20 == 19, env="Pendulum-v1")
    >>> pairs = scripted_pairs(ds, 4, ScriptedTeacher(), segment_length=5, seed=0)
    >>> len(pairs), pairs.segment_length
    (4, 5)
"""

from __future__ import annotations

import io
import json
import os
import pickle
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from agents.offline.data import OfflineDataset
from pbrl_gym._files import replaced
from pbrl_gym.errors import ConfigError, FeedbackError
from pbrl_gym.pairs import PairBatch
from pbrl_gym.sampling import repeated_pairs
from pbrl_gym.spaces import space_signature
from pbrl_gym.store import PreferenceStore
from pbrl_gym.teachers import Teacher

__all__ = [
    "LabelledPairs",
    "segment_starts",
    "check_fits",
    "query_batch",
    "labelled_batch",
    "scripted_pairs",
    "load_pt_labels",
    "save_jsonl",
    "load_jsonl",
    "open_store",
    "store_pairs",
    "load_labels",
]


@dataclass(frozen=True)
class LabelledPairs:
    """``n`` labelled segment pairs of one dataset.

    Attributes:
        starts0: ``(n,)`` int64 flat index of each first segment's first transition.
        starts1: ``(n,)`` int64 same for the second segments.
        labels: ``(n,)`` float64 probability that segment 1 is preferred (0, 0.5 or 1).
        segment_length: ``T``.
        teacher: Who gave the labels.
        dataset_id: The dataset the indices refer to.
        num_transitions: Its size ``N``.
    """

    starts0: np.ndarray
    starts1: np.ndarray
    labels: np.ndarray
    segment_length: int
    teacher: str
    dataset_id: str
    num_transitions: int

    def __len__(self) -> int:
        return int(self.labels.shape[0])


def segment_starts(dataset: OfflineDataset, segment_length: int) -> np.ndarray:
    """Every flat index where a segment of ``segment_length`` steps fits inside one episode.

    Raises:
        ConfigError: ``segment_length < 1``, or longer than every episode of the dataset.
    """
    t = int(segment_length)
    if t < 1:
        raise ConfigError(f"segment_length={t}: expected >= 1 steps.")
    lengths = dataset.episode_lengths
    if t > lengths.max():
        raise ConfigError(
            f"segment_length={t} is longer than every episode of dataset {dataset.dataset_id!r} "
            f"(longest {int(lengths.max())} steps, {dataset.num_episodes} episodes); expected "
            f"segment_length <= {int(lengths.max())}. Pass a shorter --segment-length."
        )
    keep = lengths >= t
    firsts, counts = dataset.episode_starts[keep], lengths[keep] - t + 1
    return np.concatenate([np.arange(s, s + c) for s, c in zip(firsts, counts, strict=True)])


def check_fits(
    dataset: OfflineDataset,
    starts0: np.ndarray,
    starts1: np.ndarray,
    labels: np.ndarray,
    segment_length: int,
    source: str,
) -> None:
    """Raise :class:`FeedbackError` unless every pair lies inside the dataset's episodes.

    Args:
        dataset: The dataset the indices should refer to.
        starts0: ``(n,)`` first segments' start indices.
        starts1: ``(n,)`` second segments' start indices.
        labels: ``(n,)`` labels in pbrl-gym's convention.
        segment_length: ``T``.
        source: The file or caller named in the message.
    """
    n0, n1, nl = len(starts0), len(starts1), len(labels)
    if not n0 == n1 == nl:
        raise FeedbackError(
            f"{source}: expected as many first-segment indices, second-segment indices and "
            f"labels; got {n0}, {n1} and {nl}. The files belong to different label sets."
        )
    bad_labels = ~np.isin(labels, (0.0, 0.5, 1.0))
    if bad_labels.any():
        raise FeedbackError(
            f"{source}: expected labels 0, 0.5 or 1; got {np.unique(labels[bad_labels])[:5]}."
        )
    n, t = dataset.num_transitions, int(segment_length)
    episode = np.searchsorted(dataset.episode_starts, np.arange(n), side="right") - 1
    for name, s in (("first", starts0), ("second", starts1)):
        s = np.asarray(s, np.int64)
        out = (s < 0) | (s + t > n)
        inside = ~out
        ends = np.where(inside, s + t - 1, 0)
        crosses = inside & (episode[np.where(inside, s, 0)] != episode[ends])
        if out.any() or crosses.any():
            i = int(np.flatnonzero(out | crosses)[0])
            raise FeedbackError(
                f"{source} does not fit dataset {dataset.dataset_id!r} ({n} transitions, "
                f"{dataset.num_episodes} episodes): {int(out.sum())} {name} segments of {t} "
                f"steps fall outside it and {int(crosses.sum())} cross an episode end (pair {i} "
                f"starts at {int(s[i])}). Expected start indices with start + {t} <= {n} inside "
                "one episode: the labels were made for another dataset or segment length."
            )


def query_batch(
    dataset: OfflineDataset, starts0: np.ndarray, starts1: np.ndarray, segment_length: int
) -> PairBatch:
    """The pairs as an unlabelled :class:`pbrl_gym.PairBatch` (features, dataset rewards, fresh
    ids, ``segment_ids`` the flat start indices)."""
    t = int(segment_length)
    steps = np.arange(t)
    i0 = np.asarray(starts0, np.int64)[:, None] + steps
    i1 = np.asarray(starts1, np.int64)[:, None] + steps
    n = i0.shape[0]
    act = dataset.encoder.encode_act(dataset.actions.reshape(-1, *dataset.action_space.shape))
    none = np.zeros((n, t), bool)
    source = f"{space_signature(dataset.observation_space, dataset.action_space)}|T={t}|dataset"
    return PairBatch.new(
        dataset.observations[i0], act[i0], none, dataset.rewards[i0],
        dataset.observations[i1], act[i1], none, dataset.rewards[i1],
        segment_ids0=np.asarray(starts0, np.int64), segment_ids1=np.asarray(starts1, np.int64),
        source=source,
    )  # fmt: skip


def labelled_batch(dataset: OfflineDataset, pairs: LabelledPairs) -> PairBatch:
    """``pairs`` as a labelled :class:`pbrl_gym.PairBatch` (for the store and the reward model)."""
    q = query_batch(dataset, pairs.starts0, pairs.starts1, pairs.segment_length)
    return q.labelled(pairs.labels, pairs.teacher, time.time())


def scripted_pairs(
    dataset: OfflineDataset,
    num_pairs: int,
    teacher: Teacher,
    segment_length: int = 100,
    seed: int = 0,
) -> LabelledPairs:
    """Draw ``num_pairs`` uniform segment pairs, no two alike and none of a segment with itself,
    and label them with ``teacher``.

    Pairs the teacher skips (NaN) are dropped, so fewer than ``num_pairs`` may come back.

    Raises:
        ConfigError: ``num_pairs`` below 1, or more than the distinct pairs of the dataset's
            segments.
    """
    if num_pairs < 1:
        raise ConfigError(f"scripted_pairs: num_pairs={num_pairs}; expected >= 1.")
    starts = segment_starts(dataset, segment_length)
    possible = len(starts) * (len(starts) - 1) // 2
    if num_pairs > possible:
        raise ConfigError(
            f"scripted_pairs: num_pairs={num_pairs}; expected at most {possible}, the distinct "
            f"pairs of the dataset's {len(starts)} segments of {segment_length} steps (use "
            "fewer pairs, or shorter segments)."
        )
    rng = np.random.default_rng(seed)
    s0, s1 = rng.choice(starts, num_pairs), rng.choice(starts, num_pairs)
    while (again := repeated_pairs(s0, s1)).any():  # draw those again
        s0[again], s1[again] = rng.choice(starts, again.sum()), rng.choice(starts, again.sum())
    labels = np.asarray(teacher.label(query_batch(dataset, s0, s1, segment_length)), np.float64)
    keep = ~np.isnan(labels)
    return LabelledPairs(
        s0[keep], s1[keep], labels[keep], int(segment_length), teacher.name,
        dataset.dataset_id, dataset.num_transitions,
    )  # fmt: skip


class _ArrayUnpickler(pickle.Unpickler):
    """Unpickles lists, numbers and NumPy arrays only (label files need nothing else)."""

    _ALLOWED = {
        ("numpy.core.multiarray", "_reconstruct"),
        ("numpy._core.multiarray", "_reconstruct"),
        ("numpy.core.multiarray", "scalar"),
        ("numpy._core.multiarray", "scalar"),
        ("numpy", "ndarray"),
        ("numpy", "dtype"),
        ("numpy.core.numeric", "_frombuffer"),  # arrays pickled with protocol 5
        ("numpy._core.numeric", "_frombuffer"),
        ("_codecs", "encode"),  # the bytes of arrays pickled with protocol 2
    }

    def find_class(self, module: str, name: str) -> type:
        if (module, name) in self._ALLOWED:
            return super().find_class(module, name)
        raise pickle.UnpicklingError(
            f"it references {module}.{name}, which a label file never needs"
        )


def _read_pickle(path: Path) -> np.ndarray:
    """A label-file pickle as a numeric array.

    Raises:
        FeedbackError: The file is not a pickle, references anything but lists and arrays,
            or holds something other than numbers.
    """
    try:
        value = np.asarray(_ArrayUnpickler(io.BytesIO(path.read_bytes())).load())
    except (pickle.UnpicklingError, EOFError, ValueError, TypeError, IndexError) as e:
        raise FeedbackError(
            f"label file {str(path)!r}: expected a pickled list or NumPy array of numbers "
            f"(Preference Transformer's format); it could not be read ({e})."
        ) from None
    if value.dtype.kind not in "biuf":
        raise FeedbackError(
            f"label file {str(path)!r}: expected numbers; got an array of dtype {value.dtype}."
        )
    return value


def load_pt_labels(
    folder: str | os.PathLike[str], dataset: OfflineDataset, segment_length: int = 100
) -> LabelledPairs:
    """Read Preference Transformer's human labels for ``dataset`` (see the module docs).

    Args:
        folder: The task's ``human_label/<task>`` folder.
        dataset: The dataset the indices refer to (checked with :func:`check_fits`).
        segment_length: Query length ``T`` the labels were made with (PT's ``query_len``;
            files named ``..._q{T}`` must agree).

    Raises:
        FileNotFoundError: The folder lacks the index or label files.
        FeedbackError: Lengths, label values or indices that do not fit the dataset.
    """
    root = Path(folder)
    first = sorted(root.glob("indices_num*"))
    second = sorted(root.glob("indices_2_num*"))
    label_file = root / "label_human"
    if not first or not second or not label_file.exists():
        raise FileNotFoundError(
            f"load_pt_labels({str(root)!r}): expected indices_num*, indices_2_num* and "
            f"label_human in the folder; found {sorted(p.name for p in root.glob('*'))[:10]}."
        )
    if len(first) > 1 or len(second) > 1:
        raise FeedbackError(
            f"load_pt_labels({str(root)!r}): expected one indices_num* and one indices_2_num* "
            f"file; found {[p.name for p in first + second]}. Keep only the set you mean."
        )
    for p in (first[0], second[0]):
        if "_q" in p.name and p.name.rsplit("_q", 1)[1] != str(segment_length):
            raise FeedbackError(
                f"load_pt_labels: {p.name} holds queries of {p.name.rsplit('_q', 1)[1]} steps; "
                f"got segment_length={segment_length}. Pass the file's query length."
            )
    s0 = _read_pickle(first[0]).astype(np.int64).reshape(-1)
    s1 = _read_pickle(second[0]).astype(np.int64).reshape(-1)
    raw = _read_pickle(label_file).reshape(-1)
    if len(raw) < len(s0):
        raise FeedbackError(
            f"load_pt_labels({str(root)!r}): expected at least {len(s0)} labels (one per index "
            f"pair); got {len(raw)} in label_human."
        )
    raw = raw[len(raw) - len(s0) :]  # PT reads the last num_query labels
    if not np.isin(raw, (0, 1, -1)).all():
        raise FeedbackError(
            f"load_pt_labels({str(root)!r}): expected labels 0, 1 or -1 (equal); got "
            f"{np.unique(raw[~np.isin(raw, (0, 1, -1))])[:5]}."
        )
    labels = np.where(raw == -1, 0.5, raw).astype(np.float64)
    check_fits(dataset, s0, s1, labels, segment_length, f"label folder {str(root)!r}")
    return LabelledPairs(
        s0, s1, labels, int(segment_length), f"human(pt:{root.name})", dataset.dataset_id,
        dataset.num_transitions,
    )  # fmt: skip


def save_jsonl(pairs: LabelledPairs, path: str | os.PathLike[str]) -> None:
    """Write one JSON object per pair (dataset id and size, ``T``, starts, label, teacher), as
    a whole file (an interrupted write leaves the earlier file as it was)."""
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    with replaced(path) as tmp, open(tmp, "w", encoding="utf-8") as f:
        for a, b, y in zip(pairs.starts0, pairs.starts1, pairs.labels, strict=True):
            row = {
                "dataset": pairs.dataset_id,
                "num_transitions": pairs.num_transitions,
                "segment_length": pairs.segment_length,
                "start0": int(a),
                "start1": int(b),
                "label": float(y),
                "teacher": pairs.teacher,
            }
            f.write(json.dumps(row) + "\n")


_JSONL_FIELDS = {
    "dataset": (str,),
    "num_transitions": (int,),
    "segment_length": (int,),
    "start0": (int,),
    "start1": (int,),
    "label": (int, float),
}


def _read_jsonl_rows(path: Path) -> list[dict]:
    """The rows of a :func:`save_jsonl` file, each checked for the fields and their types.

    Raises:
        FeedbackError: A line that is not a JSON object, lacks a field, or has a field of the
            wrong type (named with its line number).
    """
    rows = []
    for number, line in enumerate(path.read_text().splitlines(), start=1):
        if not line.strip():
            continue
        where = f"label file {str(path)!r} line {number}"
        try:
            row = json.loads(line)
        except json.JSONDecodeError as e:
            raise FeedbackError(
                f"{where}: expected one JSON object per line (save_jsonl's format); got "
                f"{line[:60]!r} ({e.msg})."
            ) from None
        if not isinstance(row, dict):
            raise FeedbackError(
                f"{where}: expected a JSON object; got {type(row).__name__} {line[:60]!r}."
            )
        missing = sorted(set(_JSONL_FIELDS) - set(row))
        if missing:
            raise FeedbackError(
                f"{where}: expected the fields {sorted(_JSONL_FIELDS)}; {missing} missing."
            )
        for name, types in _JSONL_FIELDS.items():
            value = row[name]
            if isinstance(value, bool) or not isinstance(value, types):
                expected = " or ".join(t.__name__ for t in types)
                raise FeedbackError(f"{where}: expected {name} of type {expected}; got {value!r}.")
        rows.append(row)
    return rows


def load_jsonl(path: str | os.PathLike[str], dataset: OfflineDataset) -> LabelledPairs:
    """Read :func:`save_jsonl`'s file for ``dataset``.

    Raises:
        FeedbackError: The file names another dataset, size or several segment lengths, or
            holds indices outside the dataset's episodes.
    """
    rows = _read_jsonl_rows(Path(path))
    if not rows:
        raise FeedbackError(f"load_jsonl({str(path)!r}): expected one pair per line; got none.")
    made_for = {(r["dataset"], r["num_transitions"]) for r in rows}
    here = (dataset.dataset_id, dataset.num_transitions)
    if made_for != {here}:
        raise FeedbackError(
            f"label file {str(path)!r} was made for dataset(s) {sorted(made_for)} (id, "
            f"transitions); got dataset {here}. Label this dataset or load the one it names."
        )
    lengths = {r["segment_length"] for r in rows}
    if len(lengths) != 1:
        raise FeedbackError(f"label file {str(path)!r}: several segment lengths {lengths}.")
    t = lengths.pop()
    s0 = np.array([r["start0"] for r in rows], np.int64)
    s1 = np.array([r["start1"] for r in rows], np.int64)
    y = np.array([r["label"] for r in rows], np.float64)
    check_fits(dataset, s0, s1, y, t, f"label file {str(path)!r}")
    teachers = sorted({r.get("teacher", "unknown") for r in rows})
    return LabelledPairs(s0, s1, y, t, ",".join(teachers), *here)


def load_labels(
    source: str | os.PathLike[str], dataset: OfflineDataset, segment_length: int = 100
) -> LabelledPairs:
    """A ``.jsonl`` file (:func:`load_jsonl`) or a PT label folder (:func:`load_pt_labels`)."""
    p = Path(source)
    if p.is_dir():
        return load_pt_labels(p, dataset, segment_length)
    if not p.exists():
        raise FileNotFoundError(
            f"load_labels({str(p)!r}): no such file or folder; expected a .jsonl export or a "
            "Preference Transformer label folder."
        )
    return load_jsonl(p, dataset)


def open_store(path: str | os.PathLike[str], dataset: OfflineDataset, segment_length: int):
    """The SQLite :class:`~pbrl_gym.store.PreferenceStore` for this dataset's spaces and ``T``."""
    enc = dataset.encoder
    signature = space_signature(dataset.observation_space, dataset.action_space)
    return PreferenceStore(path, signature, enc.obs_dim, enc.act_dim, int(segment_length))


def store_pairs(store: PreferenceStore, dataset: OfflineDataset, pairs: LabelledPairs) -> None:
    """Append ``pairs`` (segments, labels, teacher; fresh pair ids) to ``store`` in one
    transaction."""
    store.add(labelled_batch(dataset, pairs))
