from __future__ import annotations

import pytest

from agents.offline import OfflineConfig, load_minari, train_offline
from benchmarks.pendulum_datasets import make_dataset
from pbrl_gym import PreferenceConfig

KWARGS = {
    "steps": 3000, "seed": 0, "segment_length": 50, "eval_episodes": 10,
    "agent_config": OfflineConfig(hidden_sizes=(64, 64), lr=1e-3),
}  # fmt: skip
LABELS = 300


@pytest.fixture(scope="module")
def swing_up_or_random(minari_root):
    """20 Pendulum episodes: 10 swing-up (about -150, action noise 0.3), 10 uniformly random.

    Behaviour cloning averages pumping and random torques in the hanging states (normalised 62
    measured, seed 0). IQL on the true reward reaches 92, and IQL on the true rewards shuffled
    across transitions (a reward without information) 54: an extraction that does not follow
    the reward stays near behaviour cloning.
    """
    make_dataset("test/pendulum/swing-up-or-random-v0", 10, 0.3, seed=0, other="random")
    ds = load_minari("test/pendulum/swing-up-or-random-v0")
    return ds, train_offline(ds, algo="bc", **KWARGS)["eval/normalized_score"]


def _star(ds, margin):
    reward = PreferenceConfig(reward_hidden_sizes=(64, 64, 64), margin=margin)
    return train_offline(ds, algo="star", feedback=LABELS, reward_config=reward, **KWARGS)


@pytest.mark.slow
def test_offline_star_from_scripted_labels_beats_behaviour_cloning(swing_up_or_random):
    """Offline STAR (reward ensemble, Q_xi regulariser, AWR) on a plain Bradley-Terry reward
    from 300 scripted labels must pick the swing-up actions: a reward model, critic or AWR
    weighting that does not work leaves it at behaviour cloning's level or below.

    Measured on seeds 0, 2, 3, 4: 83.0, 93.7, 94.7, 90.3 against behaviour cloning's 62.4,
    48.6, 63.1, 48.3. The spread over seeds is wide: on the seeds of the benchmark protocol
    (``benchmarks/protocols/offline_table2_mixture.md``) the same settings gave 49.7, 99.3 and
    68.2 against 58.4, 62.4 and 51.0, so the thresholds hold on 5 of the 7 seeds measured.
    """
    ds, bc = swing_up_or_random
    star = _star(ds, margin=0.0)
    assert star["reward/accuracy"] > 0.9
    assert star["eval/normalized_score"] > 75.0
    assert star["eval/normalized_score"] > bc + 15.0


@pytest.mark.slow
@pytest.mark.xfail(
    strict=True,
    reason="measured on seeds 0, 2, 3, 4: 7.5, 11.2, 20.6, 23.8 with the PMR margin 0.05 against "
    "83.0, 93.7, 94.7, 90.3 with margin 0 (same labels, accuracy 0.95-0.97 for both): the margin "
    "caps every labelled pair's learned return gap at log(0.95/0.05) whatever the true gap, and "
    "the learned reward's per-step correlation with the true reward falls from 0.84-0.85 to "
    "0.30-0.61 (seeds 0 and 1)",
)
def test_offline_star_with_its_pmr_margin_beats_behaviour_cloning(swing_up_or_random):
    """The same with the paper's margin 0.05 (``PreferenceConfig``'s default)."""
    ds, bc = swing_up_or_random
    star = _star(ds, margin=0.05)
    assert star["reward/accuracy"] > 0.9
    assert star["eval/normalized_score"] > 75.0
    assert star["eval/normalized_score"] > bc + 15.0
