"""``benchmarks/paired.py``: the exact sign-flip p and the paired summary."""

import itertools
import math

import numpy as np
import pytest

from benchmarks.paired import EXACT_MAX, paired_summary, sign_flip_p


def _brute_force_p(d: np.ndarray) -> float:
    observed = d.sum()
    sums = [np.dot(s, np.abs(d)) for s in itertools.product((1.0, -1.0), repeat=len(d))]
    return float(np.mean(np.asarray(sums) >= observed - 1e-9))


@pytest.mark.parametrize("n", [1, 2, 5, 11, 14])
def test_sign_flip_p_equals_full_enumeration(n):
    d = np.random.default_rng(n).normal(20.0, 100.0, size=n)
    assert sign_flip_p(d) == pytest.approx(_brute_force_p(d), abs=1e-12)


def test_sign_flip_p_extremes_and_ties():
    assert sign_flip_p([1.0, 2.0, 4.0]) == 1 / 8  # only the observed pattern reaches 7
    assert sign_flip_p([-1.0, -2.0, -4.0]) == 1.0
    assert sign_flip_p([0.0, 0.0]) == 1.0  # every pattern ties with a zero lead
    assert sign_flip_p([3.0, 1.0, -1.0, 2.0]) == 3 / 16


def test_sign_flip_p_is_exact_at_the_largest_planned_look():
    # 42 seeds: a lead on every seed is reached only by the observed pattern
    assert sign_flip_p(np.arange(1.0, 43.0)) == 2.0**-42


@pytest.mark.parametrize("bad", [[], [[1.0, 2.0]], [1.0, float("nan")], [1.0] * (EXACT_MAX + 1)])
def test_sign_flip_p_rejects_bad_input(bad):
    with pytest.raises(ValueError, match="sign_flip_p expects"):
        sign_flip_p(bad)


def test_paired_summary_uses_only_seeds_both_have():
    a = {0: 5.0, 1: 3.0, 2: None, 3: 10.0}
    b = {0: 1.0, 1: 4.0, 2: 7.0, 4: 0.0}
    q = paired_summary(a, b)
    assert q["seeds"] == [0, 1] and q["diff"] == [4.0, -1.0] and q["n"] == 2
    assert q["mean"] == 1.5 and q["ahead"] == 1
    assert q["se"] == pytest.approx(np.std([4.0, -1.0], ddof=1) / math.sqrt(2))
    assert q["p"] == 0.5  # patterns (+4, +1) and (+4, -1) reach the observed +3


def test_paired_summary_without_common_seeds():
    q = paired_summary({0: 1.0}, {1: 2.0})
    assert q["n"] == 0 and math.isnan(q["mean"]) and math.isnan(q["p"])


def test_module_example_runs():
    import doctest

    import benchmarks.paired

    result = doctest.testmod(benchmarks.paired)
    assert result.attempted > 0 and result.failed == 0
