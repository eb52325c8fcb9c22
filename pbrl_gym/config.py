"""``PreferenceConfig``: every setting of a preference-based env, with its default, in one place.

:class:`~pbrl_gym.PreferenceEnv`, :class:`~pbrl_gym.PreferenceVectorEnv`, the reward model and
``pbrl-gym train`` all read this one dataclass: a setting has the same name in Python, on the
command line (``--field-name``), in a run's ``config.json`` and in the docs.

Example:
    >>> from pbrl_gym import PreferenceConfig
    >>> cfg = PreferenceConfig(segment_length=20)
    >>> cfg.with_overrides(margin=0.1).margin
    0.1
    >>> cfg.with_overrides(margn=0.1)
    Traceback (most recent call last):
    ...
    pbrl_gym.errors.ConfigError: PreferenceConfig has no setting 'margn' (did you mean ...
"""

from __future__ import annotations

import dataclasses
import difflib
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from pbrl_gym.errors import ConfigError
from pbrl_gym.sampling import check_sampler

__all__ = ["PreferenceConfig"]


def _is_int(x: Any) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


@dataclass(frozen=True)
class PreferenceConfig:
    """Settings of the segments, queries, feedback schedule and reward ensemble."""

    # ---------------------------------------------------------------- segments and queries
    segment_length: int = 50
    """Steps per query segment."""
    sampler: str = "disagreement"
    """Query sampler: ``disagreement`` (ensemble std of the predicted preference, PEBBLE's),
    ``uniform``, ``entropy``, ``mixed`` (half disagreement, half uniform) or ``recent`` (one
    segment of each pair from the last ``recent_window`` steps, ranked by disagreement)."""
    recent_window: int | None = None
    """Steps the ``recent`` sampler looks back for the first segment of each pair; None:
    ``feedback_every`` (the steps since the last round), or 5000 when that is None too."""
    terminal_segments: bool = True
    """While no labelled pair holds a segment that runs into a terminal state and one has been
    recorded, swap one into each query batch (see ``docs/termination.md``)."""
    candidate_factor: int = 10
    """Candidate pairs drawn per pair queried: uncertainty samplers score them; every sampler
    takes pairs of a segment with itself, or repeated pairs, only when the others run out."""
    buffer_capacity: int = 100_000
    """Env steps kept for segment queries (the oldest are dropped)."""
    non_finite: str = "error"
    """A step whose observation, action or env reward is NaN or infinite: ``error`` raises
    :class:`~pbrl_gym.SpaceError` at that step; ``skip`` returns a learned reward of 0 for it
    (``info["non_finite"] = True``) and never records it, so it reaches neither a query, nor
    the reward model, nor its input statistics."""
    # ---------------------------------------------------------------- feedback schedule
    feedback_every: int | None = None
    """Env steps between feedback rounds: the wrapper's automatic rounds (needs a teacher), or
    the agent's schedule in ``pbrl-gym train``; None: rounds only when asked
    (:meth:`~pbrl_gym.PreferenceEnv.request_feedback`), and ``pbrl-gym train`` scales it with
    ``--steps``."""
    queries_per_feedback: int = 10
    """Pairs asked per feedback round."""
    max_feedback: int = 100
    """Label budget: pairs asked over all rounds (skipped ones count)."""
    # ---------------------------------------------------------------- reward ensemble
    ensemble_size: int = 3
    """Reward ensemble members (independently initialised, each on its own shuffled batches)."""
    reward_hidden_sizes: tuple[int, ...] = (256, 256, 256)
    """Hidden layer widths of each reward network."""
    margin: float = 0.05
    """PMR margin eps in ``[0, 0.5)`` (Eq. (5)-(7) of the STAR paper); 0 is plain Bradley-Terry."""
    reward_lr: float = 3e-4
    """Adam learning rate of the reward ensemble."""
    reward_batch_size: int = 128
    """Preference pairs per gradient step and member."""
    reward_updates: int = 200
    """Epochs over all labelled pairs per reward update (PEBBLE's ``reward_update``)."""
    early_stop_accuracy: float | None = 0.97
    """End a reward update once an epoch's training accuracy exceeds this, in ``(0, 1]``
    (PEBBLE's 0.97); None or 1 trains all ``reward_updates`` epochs."""
    normalize_inputs: bool = True
    """Standardise the reward model's unbounded input features by the labelled steps' mean and
    std (see ``docs/reward-model.md``); False feeds raw features, as PEBBLE does."""
    action_inputs: bool = True
    """Learn the reward of state and action, ``r(s, a)`` (PEBBLE's); False learns a state-only
    ``r(s)`` (the action is masked out of the reward model's input)."""
    crop_steps: int = 0
    """Temporal cropping (SURF): at every gradient step each segment of a pair is cut to
    ``segment_length - crop_steps`` steps at its own random offset; 0 compares whole segments."""
    pseudo_label_threshold: float | None = None
    """Semi-supervised reward learning (SURF): unlabelled pairs of recorded segments whose
    predicted preference is at least this confident, in ``(0.5, 1)``, are trained on as labelled
    that way; None uses labelled pairs only."""
    pseudo_label_weight: float = 1.0
    """Weight of the pseudo-label loss next to the labelled pairs' loss (SURF's lambda)."""
    unlabelled_batch_size: int = 128
    """Unlabelled pairs per gradient step and member when pseudo-labelling."""
    unlabelled_pairs: int = 1000
    """Pairs of recorded segments drawn uniformly for each update when pseudo-labelling."""

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):  # NumPy scalars (np.float32(0.1), np.int64(25))
            value = getattr(self, f.name)
            if isinstance(value, np.generic):
                object.__setattr__(self, f.name, value.item())
        ints = {
            "segment_length": (self.segment_length, 1),
            "candidate_factor": (self.candidate_factor, 1),
            "buffer_capacity": (self.buffer_capacity, 1),
            "queries_per_feedback": (self.queries_per_feedback, 1),
            "max_feedback": (self.max_feedback, 0),
            "ensemble_size": (self.ensemble_size, 1),
            "reward_batch_size": (self.reward_batch_size, 1),
            "reward_updates": (self.reward_updates, 1),
            "crop_steps": (self.crop_steps, 0),
            "unlabelled_batch_size": (self.unlabelled_batch_size, 1),
            "unlabelled_pairs": (self.unlabelled_pairs, 1),
        }
        for name, (value, low) in ints.items():
            if not _is_int(value) or value < low:
                raise ConfigError(
                    f"PreferenceConfig.{name}: expected an int >= {low}; got {value!r}"
                )
        for name in ("feedback_every", "recent_window"):
            value = getattr(self, name)
            if value is not None and (not _is_int(value) or value < 1):
                raise ConfigError(
                    f"PreferenceConfig.{name}: expected None or an int >= 1; got {value!r}"
                )
        floats = {
            "margin": self.margin, "reward_lr": self.reward_lr,
            "early_stop_accuracy": self.early_stop_accuracy,
            "pseudo_label_threshold": self.pseudo_label_threshold,
            "pseudo_label_weight": self.pseudo_label_weight,
        }  # fmt: skip
        optional = ("early_stop_accuracy", "pseudo_label_threshold")
        for name, value in floats.items():
            if value is None and name in optional:
                continue
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                none = "None or " if name in optional else ""
                raise ConfigError(
                    f"PreferenceConfig.{name}: expected {none}a number; got {value!r} "
                    f"({type(value).__name__})"
                )
        if not isinstance(self.sampler, str):
            raise ConfigError(f"PreferenceConfig.sampler: expected a name; got {self.sampler!r}")
        if isinstance(self.reward_hidden_sizes, (int, str)):
            raise ConfigError(
                "PreferenceConfig.reward_hidden_sizes: expected a sequence of widths, e.g. "
                f"(256, 256); got {self.reward_hidden_sizes!r}"
            )
        check_sampler(self.sampler)
        if self.non_finite not in ("error", "skip"):
            raise ConfigError(
                f"PreferenceConfig.non_finite: expected 'error' or 'skip'; got {self.non_finite!r}"
            )
        hidden = tuple(self.reward_hidden_sizes)
        if not hidden or any(not _is_int(h) or h < 1 for h in hidden):
            raise ConfigError(
                f"PreferenceConfig.reward_hidden_sizes: expected positive int widths; got "
                f"{self.reward_hidden_sizes!r}"
            )
        object.__setattr__(self, "reward_hidden_sizes", hidden)
        if not 0.0 <= self.margin < 0.5:
            raise ConfigError(f"PreferenceConfig.margin: expected [0, 0.5); got {self.margin!r}")
        if not (self.reward_lr > 0 and math.isfinite(self.reward_lr)):
            raise ConfigError(f"PreferenceConfig.reward_lr: expected > 0; got {self.reward_lr!r}")
        e = self.early_stop_accuracy
        if e is not None and not 0.0 < e <= 1.0:
            raise ConfigError(
                f"PreferenceConfig.early_stop_accuracy: expected None or (0, 1]; got {e!r}"
            )
        for name in ("normalize_inputs", "action_inputs", "terminal_segments"):
            if not isinstance(getattr(self, name), bool):
                raise ConfigError(
                    f"PreferenceConfig.{name}: expected a bool; got {getattr(self, name)!r}"
                )
        if self.crop_steps >= self.segment_length:
            raise ConfigError(
                f"PreferenceConfig.crop_steps={self.crop_steps} leaves nothing of segments of "
                f"{self.segment_length} steps; use crop_steps < segment_length"
            )
        t = self.pseudo_label_threshold
        if t is not None and not 0.5 < t < 1.0:
            raise ConfigError(
                f"PreferenceConfig.pseudo_label_threshold: expected None or (0.5, 1); got {t!r}"
            )
        if not (self.pseudo_label_weight >= 0 and math.isfinite(self.pseudo_label_weight)):
            raise ConfigError(
                "PreferenceConfig.pseudo_label_weight: expected a finite number >= 0; got "
                f"{self.pseudo_label_weight!r}"
            )

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        """Names of every setting, in declaration order."""
        return tuple(f.name for f in dataclasses.fields(cls))

    @classmethod
    def resolve(cls, config: Any, overrides: dict[str, Any], who: str) -> PreferenceConfig:
        """``config`` (None: the defaults) with ``overrides`` applied, for the wrapper ``who``.

        Raises:
            ConfigError: If ``config`` is not a PreferenceConfig, or for a bad override.
        """
        if config is not None and not isinstance(config, cls):
            hint = " (use PreferenceConfig(**d) or keywords)" if isinstance(config, dict) else ""
            raise ConfigError(
                f"{who}: config expected a PreferenceConfig or None; got "
                f"{type(config).__name__}{hint}"
            )
        return (config or cls()).with_overrides(**overrides)

    def with_overrides(self, **overrides: Any) -> PreferenceConfig:
        """A copy with some settings replaced.

        Raises:
            ConfigError: For a name that is not a setting (with the closest names).
        """
        check_names(overrides, "PreferenceConfig")
        return dataclasses.replace(self, **overrides) if overrides else self

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-ready values (tuples become lists)."""
        return {k: list(v) if isinstance(v, tuple) else v for k, v in vars(self).items()}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> PreferenceConfig:
        """Inverse of :meth:`to_dict`; unknown keys are a :class:`ConfigError`."""
        check_names(d, "PreferenceConfig.from_dict")
        return cls(**d)


def check_names(values: dict[str, Any], who: str) -> None:
    """Raise :class:`ConfigError` naming each key of ``values`` that is not a setting."""
    known = PreferenceConfig.field_names()
    for name in values:
        if name not in known:
            close = difflib.get_close_matches(name, known, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise ConfigError(
                f"{who} has no setting {name!r}{hint}; expected one of: {', '.join(known)}"
            )
