"""Reward learning on a dataset's labelled pairs and relabelling (Algorithm 2, lines 2-4).

The reward model is :class:`pbrl_gym.reward_model.RewardModel`, the PMR ensemble that
:class:`pbrl_gym.PreferenceEnv` trains online, configured by the reward settings of a
:class:`pbrl_gym.PreferenceConfig` (``margin=0`` gives the plain Bradley-Terry model of the
"MR" column of Table 2).

Example:
    >>> import numpy as np
    >>> from agents.offline.data import from_arrays
    >>> from agents.offline.labels import scripted_pairs
    >>> from pbrl_gym import PreferenceConfig
    >>> from pbrl_gym.teachers import ScriptedTeacher
    >>> ds = from_arrays(np.random.default_rng(0).normal(size=(60, 3)), np.zeros((60, 1)),
    ...                  np.arange(60.0), np.zeros(60, bool), np.arange(60) % 20 == 19,
    ...                  env="Pendulum-v1")
    >>> pairs = scripted_pairs(ds, 8, ScriptedTeacher(), segment_length=5, seed=0)
    >>> cfg = PreferenceConfig(ensemble_size=2, reward_hidden_sizes=(16,), reward_updates=5)
    >>> model, info = fit_reward(ds, pairs, cfg, seed=0)
    >>> relabel(ds, model).shape
    (60,)
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from agents.offline.data import OfflineDataset
from agents.offline.labels import LabelledPairs, labelled_batch
from pbrl_gym.config import PreferenceConfig
from pbrl_gym.reward_model import RewardModel

__all__ = ["fit_reward", "relabel"]


def fit_reward(
    dataset: OfflineDataset,
    pairs: LabelledPairs,
    config: PreferenceConfig | None = None,
    seed: int = 0,
) -> tuple[RewardModel, dict[str, float]]:
    """Train a reward ensemble on ``pairs`` of ``dataset``'s segments (Eq. (6), or (2) with
    ``margin=0``).

    Returns:
        The trained model and its training info (loss, accuracy, epochs).
    """
    model = RewardModel(dataset.encoder, config or PreferenceConfig(), seed=seed)
    info = model.train(labelled_batch(dataset, pairs))
    return model, info


def relabel(dataset: OfflineDataset, model: RewardModel, chunk_size: int = 32768) -> np.ndarray:
    """Learned rewards ``r_hat(s_t, a_t)`` of every transition, ``(N,)`` float32.

    Runs in chunks of ``chunk_size`` transitions, so the extra memory is a few chunk-sized
    activations whatever the dataset's size. The dataset holds encoded features, which the
    model takes as they are (:meth:`RewardModel.predict_features`, as it was trained on them):
    encoding them again would, e.g., scale uint8 pixels by 1/255 twice. A float Box, whose
    encoding is a reshape, takes the online replay buffer's faster path
    (:meth:`RewardModel.relabel`, multi-threaded NumPy in its own chunks).
    """
    space = dataset.observation_space
    if isinstance(space, gym.spaces.Box) and np.issubdtype(space.dtype, np.floating):
        obs = dataset.observations.reshape(-1, *space.shape)
        return model.relabel(obs, dataset.actions.reshape(-1, *dataset.action_space.shape))
    act = dataset.encoder.encode_act(dataset.actions.reshape(-1, *dataset.action_space.shape))
    out = np.empty(dataset.num_transitions, np.float32)
    for start in range(0, dataset.num_transitions, chunk_size):
        stop = start + chunk_size
        out[start:stop] = model.predict_features(dataset.observations[start:stop], act[start:stop])
    return out
