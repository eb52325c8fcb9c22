"""The ranking figures of ``benchmarks/inspect_checkpoint.py --episodes``."""

import math

import numpy as np

from benchmarks.inspect_checkpoint import _pair_accuracy, _rank_corr


def test_rank_corr_is_one_for_a_monotone_map_and_minus_one_reversed():
    true = np.array([3.0, 1.0, 7.0, 2.0])
    assert _rank_corr(true, np.exp(true)) == 1.0
    assert _rank_corr(true, -true) == -1.0


def test_pair_accuracy_counts_only_pairs_wider_than_the_gap():
    true = np.array([0.0, 10.0, 50.0, 55.0])
    # The learned returns swap the close pair (50 vs 55) and the 0 vs 10 pair: both are within
    # a gap of 20, so they do not count; every wider pair is ordered right.
    learned = np.array([1.0, 0.0, 9.0, 8.0])
    assert _pair_accuracy(true, learned, min_gap=20.0) == 1.0
    # With no gap every ordered pair counts: 4 of 6 are right.
    assert math.isclose(_pair_accuracy(true, learned, min_gap=0.0), 4 / 6)


def test_pair_accuracy_is_nan_without_a_wide_pair():
    assert math.isnan(_pair_accuracy(np.array([1.0, 2.0]), np.array([2.0, 1.0]), min_gap=5.0))
