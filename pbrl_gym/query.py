"""Query batches: pairs of segments shown to a teacher."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["QueryBatch"]


@dataclass(frozen=True)
class QueryBatch:
    """``n`` pairs of segments of ``T`` steps awaiting labels.

    Attributes:
        obs0: ``(n, T, obs_dim)`` float32 observation features of the first segments.
        act0: ``(n, T, act_dim)`` float32 action features of the first segments.
        obs1: ``(n, T, obs_dim)`` of the second segments.
        act1: ``(n, T, act_dim)`` of the second segments.
        true_rewards0: ``(n, T)`` env rewards of the first segments (for scripted teachers and
            evaluation only; never seen by the reward model).
        true_rewards1: ``(n, T)`` env rewards of the second segments.
        absorbing0: ``(n, T)`` bool, padding after a terminal step in the first segments.
        absorbing1: ``(n, T)`` bool, same for the second segments.
        ids: ``(n,)`` int64 pair ids, unique within a wrapper and its store.
        segment_ids0: ``(n,)`` int64 global step index where each first segment starts.
        segment_ids1: ``(n,)`` int64 same for the second segments.
    """

    obs0: np.ndarray
    act0: np.ndarray
    obs1: np.ndarray
    act1: np.ndarray
    true_rewards0: np.ndarray
    true_rewards1: np.ndarray
    absorbing0: np.ndarray
    absorbing1: np.ndarray
    ids: np.ndarray
    segment_ids0: np.ndarray
    segment_ids1: np.ndarray

    def __len__(self) -> int:
        return int(self.ids.shape[0])

    @property
    def segment_length(self) -> int:
        """``T``."""
        return int(self.obs0.shape[1])

    def select(self, index: np.ndarray) -> QueryBatch:
        """The sub-batch at ``index`` (an integer or boolean array)."""
        return QueryBatch(**{k: v[index] for k, v in self.__dict__.items()})
