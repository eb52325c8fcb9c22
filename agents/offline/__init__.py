"""Offline preference-based RL on Minari datasets (Algorithm 2 of the STAR paper).

A run learns a reward from preference labels over the dataset's segments (scripted, or
imported from Preference Transformer's human-label files or pbrl-gym's JSONL export), relabels
the dataset with it and trains an offline agent; IQL and TD3+BC on the dataset's true reward
are the references. See ``docs/offline.md``.

Example:
    >>> from agents.offline import ALGOS
    >>> sorted(ALGOS)
    ['bc', 'iql', 'mr', 'star', 'td3bc']
"""

from __future__ import annotations

from agents.offline.agent import KINDS, OfflineAgent, OfflineConfig
from agents.offline.data import OfflineDataset, from_arrays, load_dataset, load_minari
from agents.offline.labels import (
    LabelledPairs,
    load_jsonl,
    load_labels,
    load_pt_labels,
    save_jsonl,
    scripted_pairs,
)
from agents.offline.loop import resume_offline
from agents.offline.reward import fit_reward, relabel
from agents.offline.train import ALGOS, train_offline

__all__ = [
    "ALGOS",
    "KINDS",
    "LabelledPairs",
    "OfflineAgent",
    "OfflineConfig",
    "OfflineDataset",
    "fit_reward",
    "from_arrays",
    "load_dataset",
    "load_jsonl",
    "load_labels",
    "load_minari",
    "load_pt_labels",
    "relabel",
    "resume_offline",
    "save_jsonl",
    "scripted_pairs",
    "train_offline",
]
