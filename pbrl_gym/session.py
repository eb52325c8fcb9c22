"""The state behind :class:`~pbrl_gym.PreferenceEnv` and its vector twin.

A :class:`PreferenceSession` owns the segment buffer, the reward model, the labelled pairs, the
optional store and teacher, and the feedback schedule. The wrappers only translate env steps
into :meth:`PreferenceSession.record` calls.
"""

from __future__ import annotations

import math
import time
import uuid
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from gymnasium import spaces

from pbrl_gym.arguments import check_arguments, is_count
from pbrl_gym.config import PreferenceConfig
from pbrl_gym.errors import ConfigError, FeedbackError, QueryError, SpaceError, StoreError
from pbrl_gym.pairs import PairBatch, check_labels, check_shapes, check_teachers, step_features
from pbrl_gym.reward_model import RewardModel
from pbrl_gym.sampling import (
    RECENT_FIRST,
    SAMPLERS,
    UNIFORM_SHARE,
    check_sampler,
    pick_candidates,
    repeated_pairs,
)
from pbrl_gym.segments import SegmentBuffer, Segments
from pbrl_gym.spaces import FeatureEncoder, check_supported, space_signature
from pbrl_gym.store import PreferenceStore
from pbrl_gym.teachers import Teacher

__all__ = ["PreferenceSession"]

RewardCallback = Callable[[dict[str, float]], None]
DEFAULT_RECENT_STEPS = 5000
"""Window of the ``"recent"`` sampler's first segments without an automatic feedback schedule
(with one, the window is ``feedback_every``)."""

_EPISODES_BEFORE_FIT_WARNING = 5
MAX_PAIRS_PER_QUERY = 10_000
"""Largest ``n`` of one :meth:`PreferenceSession.query` call."""


class PreferenceSession:
    """Segments, reward model, labels, store and schedule of one preference-based env.

    See :class:`pbrl_gym.PreferenceEnv` for the meaning of the arguments.
    """

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        config: PreferenceConfig,
        *,
        who: str,
        num_streams: int = 1,
        teacher: Teacher | None = None,
        store: str | Path | None = None,
        seed: int | None = None,
    ) -> None:
        check_supported(observation_space, action_space, who)
        check_arguments(who, config, teacher, store, seed)
        self.who = who
        self.config = config
        self.teacher = teacher
        self.encoder = FeatureEncoder(observation_space, action_space)
        self.reward_model = RewardModel(self.encoder, config, seed=seed)
        self.segments = SegmentBuffer(
            self.encoder.obs_dim,
            self.encoder.act_dim,
            config.segment_length,
            config.buffer_capacity,
            num_streams,
        )
        self.rng = np.random.default_rng(seed)
        self._terminal_rng = np.random.default_rng(None if seed is None else (seed, 1))
        signature = space_signature(observation_space, action_space)
        self.signature = signature
        """Both spaces as text (:func:`~pbrl_gym.spaces.space_signature`)."""
        self.source = f"{signature}|T={config.segment_length}|{uuid.uuid4().hex}"
        """What this session's query batches carry as :attr:`PairBatch.source`."""
        self._callbacks: list[RewardCallback] = []
        self._pairs: list[PairBatch] = []
        self._asked: set[int] = set()
        self.num_queries = 0
        self._since_feedback = 0
        self._due = False
        self._episodes = 0
        self._fit_checked = False
        self.last_train_info: dict[str, float] = {}
        self.store: PreferenceStore | None = None
        if store is not None:
            self.store = PreferenceStore(
                store,
                signature,
                self.encoder.obs_dim,
                self.encoder.act_dim,
                config.segment_length,
            )
            restored = self.store.load()
            recorded = self.store.recorded_queries()  # skipped pairs counted; None: older store
            if recorded is None and not len(restored):
                self.store.record_queries(0)  # a new store: every round's count goes in it
            self.num_queries = len(restored) if recorded is None else recorded
            if len(restored):
                self._pairs.append(restored)
                self.train_reward()

    @property
    def _has_terminal_label(self) -> bool:
        """Whether a stored pair holds a segment that reaches a terminal state."""
        return any(b.absorbing0.any() or b.absorbing1.any() for b in self._pairs)

    @property
    def sampler(self) -> str:
        """The default query sampler."""
        return self.config.sampler

    @property
    def feedback_every(self) -> int | None:
        """Env steps between automatic rounds (None: none)."""
        return self.config.feedback_every

    @property
    def max_feedback(self) -> int:
        """Label budget."""
        return self.config.max_feedback

    # ------------------------------------------------------------------ recording
    @property
    def segment_length(self) -> int:
        return self.segments.segment_length

    @property
    def num_feedback(self) -> int:
        """Stored (non-skipped) labels, restored ones included."""
        return sum(len(b) for b in self._pairs)

    def non_finite_step(
        self, obs_feat: np.ndarray, act_feat: np.ndarray, true_reward: float, stream: int
    ) -> float:
        """Handle a step holding NaN or inf (``config.non_finite``): raise, or leave it out of
        the buffer (no segment spans it) and return the learned reward 0."""
        if self.config.non_finite == "error":
            parts = [
                name
                for name, v in (("observation", obs_feat), ("action", act_feat))
                if not np.isfinite(v).all()
            ]
            if not math.isfinite(true_reward):
                parts.append(f"reward ({true_reward})")
            raise SpaceError(
                f"{self.who}.step: the env gave a non-finite (NaN or inf) {' and '.join(parts)} "
                f"at step {self.segments.total_steps + 1}; such a step would turn every learned "
                "reward into NaN. Fix the env, or pass non_finite='skip' to leave such steps out."
            )
        self.segments.end_episode(stream)
        return 0.0

    def episode_ended(self, stream: int) -> None:
        """Mark the end of ``stream``'s episode; warn once if several episodes ended and still
        no segment of ``segment_length`` steps fits in any of them."""
        self.segments.end_episode(stream)
        self._episodes += 1
        if self._fit_checked or self._episodes < _EPISODES_BEFORE_FIT_WARNING:
            return
        self._fit_checked = True
        if self.segments.num_valid_starts() == 0:
            warnings.warn(
                f"{self.who}: {self._episodes} episodes ended and none held a complete segment "
                f"of {self.segment_length} steps (an episode must last that long, or terminate "
                "sooner), so no pair can be queried; use a shorter segment_length",
                stacklevel=3,
            )

    def after_steps(self, k: int) -> dict[str, float] | None:
        """Advance the automatic schedule by ``k`` env steps; run a round when one is due."""
        if self.feedback_every is None:
            return None
        self._since_feedback += k
        if self._since_feedback >= self.feedback_every:
            self._since_feedback -= self.feedback_every
            self._due = True
        if self._due and self.num_queries < self.max_feedback:
            if self.segments.num_valid_starts() == 0:
                return None  # retried on the next step
            self._due = False
            return self.request_feedback()
        self._due = False
        return None

    # ------------------------------------------------------------------ queries
    def query(self, n: int, sampler: str | None = None, window: int | None = None) -> PairBatch:
        """Draw ``n`` pairs of segments, chosen by ``sampler`` (default: the configured one);
        with ``window``, both segments of every candidate start in the last ``window`` steps
        (QPA's policy-aligned queries; every start is eligible while none is complete)."""
        if not is_count(n):
            raise QueryError(f"{self.who}.query(n): expected an int n >= 1; got {n!r}")
        n = int(n)
        if n > MAX_PAIRS_PER_QUERY:
            raise QueryError(
                f"{self.who}.query({n}): at most {MAX_PAIRS_PER_QUERY} pairs per call (each pair "
                "holds two segments in memory); ask in several calls"
            )
        name = check_sampler(self.sampler if sampler is None else sampler)
        if window is not None and not is_count(window):
            raise QueryError(
                f"{self.who}.query(window): expected None or an int number of steps >= 1; got "
                f"{window!r}"
            )
        available = self.segments.num_valid_starts()
        if available < 2:
            raise QueryError(
                f"{self.who}.query: {available} complete segment(s) of {self.segment_length} "
                "steps recorded; a pair needs two. Step the env further before querying."
            )
        most = available * (available - 1) // 2
        if n > most:
            raise QueryError(
                f"{self.who}.query({n}): only {available} complete segments are recorded, so "
                f"at most {most} distinct pairs can be drawn; ask for fewer pairs or step the "
                "env further"
            )
        score = SAMPLERS[name]
        # Unscored samplers draw as many candidates too, so that pairs of a segment with itself
        # or repeated pairs (ranked last) are rarely needed when few segments are recorded.
        m = max(min(n * self.config.candidate_factor, 20_000), 2 * n)
        both = None if window is None else self.segments.total_steps - int(window)
        since = both
        if name in RECENT_FIRST and both is None:
            since = self.segments.total_steps - (self.feedback_every or DEFAULT_RECENT_STEPS)
        seg0 = self.segments.sample(m, self.rng, since=since)
        seg1 = self.segments.sample(m, self.rng, since=both)
        if score is None:
            scores = np.zeros(m)  # candidates are already in random order
        else:
            x0 = step_features(seg0.obs, seg0.act, seg0.absorbing)
            x1 = step_features(seg1.obs, seg1.act, seg1.absorbing)
            scores = score(self.reward_model.pair_probabilities(x0, x1))
        # A segment compared with itself, or a pair drawn twice, teaches nothing: rank last.
        scores = np.where(repeated_pairs(seg0.ids, seg1.ids), -np.inf, scores)
        top = pick_candidates(scores, n, n_random=int(n * UNIFORM_SHARE[name]))
        seg1, top1 = self._with_a_terminal_segment(seg0, seg1, top)
        return PairBatch.new(
            obs0=seg0.obs[top], act0=seg0.act[top], absorbing0=seg0.absorbing[top],
            true_rewards0=seg0.true_rewards[top],
            obs1=seg1.obs[top1], act1=seg1.act[top1], absorbing1=seg1.absorbing[top1],
            true_rewards1=seg1.true_rewards[top1],
            segment_ids0=seg0.ids[top], segment_ids1=seg1.ids[top1], source=self.source,
        )  # fmt: skip

    def _with_a_terminal_segment(
        self, seg0: Segments, seg1: Segments, top: np.ndarray
    ) -> tuple[Segments, np.ndarray]:
        """Second segments and their indices, so that the labelled pairs come to hold a segment
        that reaches a terminal state as soon as one was recorded: the absorbing state's learned
        value (the reward of "the episode ended") is otherwise fixed by nothing the teacher said.
        While no stored pair and no pair of this batch holds one, the last pair's second segment
        is swapped for a terminal one (drawn with a generator of its own, so that queries that
        need no swap are as they would be without this rule)."""
        if not self.config.terminal_segments or self._has_terminal_label:
            return seg1, top
        if seg0.absorbing[top].any() or seg1.absorbing[top].any():
            return seg1, top
        if self.segments.num_terminal_starts() == 0:
            return seg1, top
        extra = self.segments.sample(1, self._terminal_rng, terminal=True)
        joined = Segments(*(np.concatenate((a, b)) for a, b in zip(
            (seg1.obs, seg1.act, seg1.absorbing, seg1.true_rewards, seg1.ids),
            (extra.obs, extra.act, extra.absorbing, extra.true_rewards, extra.ids),
            strict=True,
        )))  # fmt: skip
        top1 = top.copy()
        top1[-1] = len(seg1.ids)
        return joined, top1

    def give_feedback(
        self, batch: PairBatch, labels: Any, teacher: str | Sequence[str] = "user"
    ) -> int:
        """Store labels for ``batch`` given by ``teacher`` (one name, or one per pair); returns
        how many were stored (NaN ones are skipped). Nothing is recorded as asked unless the
        labels reached the store (when there is one)."""
        if not isinstance(batch, PairBatch):
            raise FeedbackError(
                f"{self.who}.give_feedback expects the PairBatch returned by query(); "
                f"got {type(batch).__name__}"
            )
        if batch.source != self.source:
            made_for = batch.source.rsplit("|", 1)[0] or "(no source)"
            mine = self.source.rsplit("|", 1)[0]
            why = (
                "another wrapper of the same env"
                if made_for == mine
                else f"another env or segment length ({made_for}; this one is {mine})"
            )
            raise FeedbackError(
                f"{self.who}.give_feedback: this batch was drawn by {why}; label batches "
                "returned by this wrapper's query()"
            )
        enc = self.encoder
        check_shapes(batch, self.segment_length, enc.obs_dim, enc.act_dim, self.who)
        lab = check_labels(labels, len(batch), self.who)
        done = [i for i in batch.ids.tolist() if i in self._asked]
        if done:
            raise FeedbackError(
                f"{self.who}.give_feedback: {len(done)} of these pairs were already given feedback "
                "(labelled, or skipped with NaN); each pair takes feedback once. Query new pairs."
            )
        names = check_teachers(teacher, len(batch), self.who)
        keep = ~np.isnan(lab)
        if not keep.any():
            self._asked.update(batch.ids.tolist())
            return 0
        kept = (
            names if isinstance(names, str) else [n for n, k in zip(names, keep, strict=True) if k]
        )
        sub = batch.select(keep).labelled(lab[keep], kept, time.time())
        if self.store is not None:
            self.store.add(sub)  # raises before anything is recorded here
        self._asked.update(batch.ids.tolist())
        self._pairs.append(sub)
        return int(keep.sum())

    def pairs(self) -> PairBatch:
        """All stored pairs (restored ones first)."""
        if not self._pairs:
            enc = self.encoder
            return PairBatch.empty(self.segment_length, enc.obs_dim, enc.act_dim)
        merged = PairBatch.concat(self._pairs)
        self._pairs = [merged]
        return merged

    # ------------------------------------------------------------------ training
    def on_reward_update(self, callback: RewardCallback) -> None:
        """Register ``callback(info)``, called after every reward model update."""
        if not callable(callback):
            raise ConfigError(f"on_reward_update needs a callable; got {type(callback).__name__}")
        self._callbacks.append(callback)

    def train_reward(self) -> dict[str, float]:
        """Train the reward ensemble on every stored pair (PMR loss); fires the callbacks."""
        if self.num_feedback == 0:
            raise QueryError(
                f"{self.who}.train_reward needs at least one stored label; call query() and "
                "give_feedback() first"
            )
        pairs = self.pairs()
        info = self.reward_model.train(pairs, unlabelled=self._unlabelled_pairs(pairs))
        info["num_feedback"] = float(self.num_feedback)
        self.last_train_info = info
        for cb in self._callbacks:
            cb(dict(info))
        return info

    def _unlabelled_pairs(self, labelled: PairBatch) -> tuple[np.ndarray, np.ndarray] | None:
        """Step features of pairs of recorded segments to pseudo-label, if the model uses them.

        Drawn uniformly from the segment buffer; while it holds no complete segment (labels
        restored from a store before any step), the labelled pairs' segments are re-paired.
        """
        cfg = self.config
        if cfg.pseudo_label_threshold is None:
            return None
        k = cfg.unlabelled_pairs
        if self.segments.num_valid_starts() == 0:
            pool = np.concatenate(labelled.features())
            pick = self.rng.integers(0, len(pool), size=(2, k))
            return pool[pick[0]], pool[pick[1]]
        seg0 = self.segments.sample(k, self.rng)
        seg1 = self.segments.sample(k, self.rng)
        return (
            step_features(seg0.obs, seg0.act, seg0.absorbing),
            step_features(seg1.obs, seg1.act, seg1.absorbing),
        )

    def request_feedback(
        self, n: int | None = None, sampler: str | None = None, window: int | None = None
    ) -> dict[str, float] | None:
        """One round: query (``sampler`` and ``window`` as :meth:`query`), label with the
        teacher, store, train, fire callbacks.

        Returns:
            The training info, or None when the label budget is spent, fewer than two complete
            segments are recorded, or the round stored no label and none was stored before.
        """
        if self.teacher is None:
            raise ConfigError(
                f"{self.who}.request_feedback needs a teacher; pass teacher=... at construction "
                "or label query() batches yourself with give_feedback()"
            )
        if n is not None and not is_count(n):
            raise QueryError(
                f"{self.who}.request_feedback(n): expected None or an int n >= 1; got {n!r}"
            )
        budget = self.max_feedback - self.num_queries
        k = min(n or self.config.queries_per_feedback, budget, self.segments.num_valid_starts())
        if k <= 0 or self.segments.num_valid_starts() < 2:
            return None
        batch = self.query(k, sampler, window)
        labels = self.teacher.label(batch)
        if np.shape(labels) not in ((k,), (k, 1)):
            raise FeedbackError(
                f"{self.who}.request_feedback: the teacher {type(self.teacher).__name__}.label() "
                f"returned labels of shape {np.shape(labels)} for {k} pairs; expected ({k},)"
            )
        self.num_queries += k
        if self.store is not None:
            self.store.record_queries(self.num_queries)
        names = getattr(self.teacher, "pair_names", None)  # one per pair (the web teacher's)
        if names is None or len(names) != len(batch):
            names = getattr(self.teacher, "name", "teacher")
        stored = self.give_feedback(batch, labels, names)
        if stored == 0 and self.num_feedback == 0:
            return None
        return self.train_reward()

    def close(self) -> None:
        """Close the store (labels are already committed)."""
        if self.store is not None:
            self.store.close()

    # ------------------------------------------------------------------ checkpoints
    def state_dict(self) -> dict[str, Any]:
        """Reward model, labelled pairs, recorded segments, counters and RNG state."""
        pairs = self.pairs()
        return {
            "spaces": self.signature,
            "segment_length": self.config.segment_length,
            "reward_model": self.reward_model.state_dict(),
            "pairs": {k: v for k, v in vars(pairs).items() if k != "source"},
            "num_queries": self.num_queries,
            "asked": sorted(self._asked),
            "since_feedback": self._since_feedback,
            "rng": self.rng.bit_generator.state,
            "terminal_rng": self._terminal_rng.bit_generator.state,
            "segments": self.segments.state_dict(),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore what :meth:`state_dict` returned (pairs replace the current ones).

        The recorded segments are restored when the saved env had the same number of sub-envs
        and buffer size; otherwise (a single env's state loaded into a vector env, say) this
        env keeps its own, and the reward model, labels and counters move over.

        Raises:
            StoreError: If the state was saved from an env with other spaces, another
                segment length or another reward ensemble; nothing is changed then.
        """
        needed = ("reward_model", "pairs", "asked", "num_queries", "since_feedback", "rng",
                  "terminal_rng")  # fmt: skip
        missing = [k for k in needed if k not in state] if isinstance(state, dict) else needed
        if missing:
            what = sorted(state)[:8] if isinstance(state, dict) else type(state).__name__
            raise StoreError(
                f"{self.who}.load_state_dict: expected a state written by state_dict() or save(); "
                f"got {what}, without {list(missing)}."
            )
        saved = (state.get("spaces", self.signature), state.get("segment_length"))
        if saved[0] != self.signature or saved[1] not in (None, self.config.segment_length):
            raise StoreError(
                f"{self.who}.load_state_dict: the state was saved from an env with "
                f"{saved[0]} and segment_length={saved[1]}; this env has {self.signature} and "
                f"segment_length={self.config.segment_length}. Load it into an env with the "
                "same spaces and segment length."
            )
        try:
            pairs = PairBatch(**state["pairs"])  # before anything changes
        except (TypeError, ValueError) as exc:
            raise StoreError(
                f"{self.who}.load_state_dict: the state's pairs are damaged ({exc}); expected "
                "a state written by state_dict() or save()."
            ) from None
        self.reward_model.load_state_dict(state["reward_model"])
        self._pairs = [pairs] if len(pairs) else []
        self._asked = set(state["asked"])
        self.num_queries = int(state["num_queries"])
        self._since_feedback = int(state["since_feedback"])
        self.rng.bit_generator.state = state["rng"]
        self._terminal_rng.bit_generator.state = state["terminal_rng"]
        saved = state.get("segments")
        if saved is None:  # a checkpoint written before segments were saved
            warnings.warn(
                f"{self.who}.load_state_dict: the checkpoint holds no recorded segments; queries "
                "draw only from the steps recorded after loading it",
                stacklevel=2,
            )
        elif self.segments.same_layout(saved):
            self.segments.load_state_dict(saved)
