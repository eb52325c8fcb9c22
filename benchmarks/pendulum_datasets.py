"""Pendulum-v1 Minari datasets of scripted controllers, for the offline tests and
``benchmarks/bench_offline_mixture.py``.

Three behaviour policies (Pendulum's dynamics: theta'' = 15 sin(theta) + 3 u, |u| <= 2):
``swing_up`` pumps energy until near upright, then balances with PD control (about -150 per
episode); ``damp`` brakes the pendulum so that it stays hanging (about -1350 to -1900 with
action noise 0.3, below a random policy); ``uniform`` acts at random (about -1250). A dataset
mixes noisy swing-up episodes with one of the others, so its mean action in the hanging states
is no good: behaviour cloning fails where reward-weighted policy extraction succeeds.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from agents.offline.collect import episode_buffer

REF_MIN, REF_MAX = -1250.0, -150.0


def swing_up(obs: np.ndarray) -> np.ndarray:
    """Energy pumping far from upright, PD control near it; ``obs = (cos, sin, theta_dot)``."""
    c, s, w = (float(x) for x in obs)
    theta = np.arctan2(s, c)
    if c > 0.85:
        u = -(10.0 * theta + 2.0 * w)
    else:
        energy = 0.5 * w**2 + 15.0 * c
        u = 2.0 * np.sign(w * (15.0 - energy)) if abs(w) > 1e-3 else 2.0
    return np.array([np.clip(u, -2.0, 2.0)], np.float32)


def damp(obs: np.ndarray) -> np.ndarray:
    """Full torque against the angular velocity."""
    return np.array([-2.0 * np.sign(float(obs[2]))], np.float32)


def uniform(seed: int):
    """A uniformly random policy (about -1250 per episode) with its own generator."""
    rng = np.random.default_rng(seed)
    return lambda obs: rng.uniform(-2.0, 2.0, 1).astype(np.float32)


def make_dataset(dataset_id: str, episodes: int, noise: float, seed: int, other: str = "damp"):
    """``episodes`` swing-up episodes with action noise ``noise`` and ``episodes`` of ``other``:
    ``"damp"`` (with the same noise) or ``"random"`` (uniform actions), as one Minari dataset."""
    import minari

    env = gym.make("Pendulum-v1")
    rng = np.random.default_rng(seed)
    runs = [(swing_up, noise, seed + i) for i in range(episodes)]
    for i in range(episodes):
        s = seed + 1000 + i
        runs.append((damp, noise, s) if other == "damp" else (uniform(s), 0.0, s))
    buffers = [episode_buffer(p, env, nz, rng, s, i) for i, (p, nz, s) in enumerate(runs)]
    return minari.create_dataset_from_buffers(
        dataset_id, buffers, env=env.spec, ref_min_score=REF_MIN, ref_max_score=REF_MAX,
        algorithm_name=f"swing-up and {other} controllers", author="pbrl-gym tests",
        author_email="none", code_permalink="none", description="tests",
    )  # fmt: skip
