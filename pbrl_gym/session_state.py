"""Checkpoints of a :class:`~pbrl_gym.session.PreferenceSession`: what
:meth:`~pbrl_gym.PreferenceEnv.state_dict` returns and
:meth:`~pbrl_gym.PreferenceEnv.load_state_dict` restores. A companion of the session module: it
reads and sets the session's private counters.

Example:
    >>> import gymnasium as gym
    >>> from pbrl_gym import PreferenceEnv
    >>> env = PreferenceEnv(gym.make("Pendulum-v1"), segment_length=5, seed=0)
    >>> other = PreferenceEnv(gym.make("Pendulum-v1"), segment_length=5, seed=1)
    >>> load_session_state(other.session, session_state(env.session))
    >>> other.num_queries
    0
"""

from __future__ import annotations

import warnings
from typing import TYPE_CHECKING, Any

import numpy as np

from pbrl_gym.errors import StoreError
from pbrl_gym.pairs import PairBatch

if TYPE_CHECKING:
    from pbrl_gym.session import PreferenceSession

__all__ = ["load_session_state", "session_state"]

_NEEDED = ("reward_model", "pairs", "asked", "num_queries", "since_feedback", "rng",
           "terminal_rng")  # fmt: skip


def session_state(session: PreferenceSession) -> dict[str, Any]:
    """Reward model, labelled pairs, recorded segments, counters and RNG states (the session's
    and its teacher's)."""
    pairs = session.pairs()
    return {
        "spaces": str(session.signature),
        "segment_length": session.config.segment_length,
        "reward_model": session.reward_model.state_dict(),
        "pairs": {k: v for k, v in vars(pairs).items() if k != "source"},
        "num_queries": session.num_queries,
        "asked": sorted(session._asked),
        "since_feedback": session._since_feedback,
        "rng": session.rng.bit_generator.state,
        "terminal_rng": session._terminal_rng.bit_generator.state,
        "segments": session.segments.state_dict(),
        "teacher_rng": _teacher_rng(session),
    }


def _teacher_rng(session: PreferenceSession) -> dict[str, Any] | None:
    """The bit-generator state of the teacher's ``rng`` (a scripted teacher's mistakes and
    ties), so that a resumed run draws what the uninterrupted one would; None without one."""
    rng = getattr(session.teacher, "rng", None)
    return rng.bit_generator.state if isinstance(rng, np.random.Generator) else None


def load_session_state(session: PreferenceSession, state: dict[str, Any]) -> None:
    """Restore what :func:`session_state` returned into ``session`` (pairs replace its own).

    The recorded segments are restored when the saved env had the same number of sub-envs and
    buffer size; otherwise (a single env's state loaded into a vector env, say) the session
    keeps its own, and the reward model, labels and counters move over. A session with a store
    keeps the stored pairs the state lacks (labels committed after the checkpoint was taken;
    they are trained on at the next update), and its label count is at least the store's.

    Raises:
        StoreError: If the state was saved from an env with other spaces, another segment
            length or another reward ensemble; nothing is changed then.
    """
    who = session.who
    missing = [k for k in _NEEDED if k not in state] if isinstance(state, dict) else _NEEDED
    if missing:
        what = sorted(state)[:8] if isinstance(state, dict) else type(state).__name__
        raise StoreError(
            f"{who}.load_state_dict: expected a state written by state_dict() or save(); "
            f"got {what}, without {list(missing)}."
        )
    spaces = state.get("spaces", str(session.signature))
    length = state.get("segment_length")
    if not session.signature.matches(spaces) or length not in (
        None,
        session.config.segment_length,
    ):
        raise StoreError(
            f"{who}.load_state_dict: the state was saved from an env with {spaces} and "
            f"segment_length={length}; this env has {session.signature} and "
            f"segment_length={session.config.segment_length}. Load it into an env with the "
            "same spaces and segment length."
        )
    try:
        pairs = PairBatch(**state["pairs"])  # before anything changes
    except (TypeError, ValueError) as exc:
        raise StoreError(
            f"{who}.load_state_dict: the state's pairs are damaged ({exc}); expected a state "
            "written by state_dict() or save()."
        ) from None
    num_queries = int(state["num_queries"])
    asked = set(state["asked"])
    if session.store is not None:  # labels the store committed after the checkpoint stay
        stored = session.store.load()
        newer = stored.select(~np.isin(stored.ids, pairs.ids))
        if len(newer):
            pairs = PairBatch.concat([pairs, newer]) if len(pairs) else newer
            asked.update(newer.ids.tolist())
        num_queries = max(num_queries, session.store.recorded_queries() or 0)
    session.reward_model.load_state_dict(state["reward_model"])
    session._pairs = [pairs] if len(pairs) else []
    session._asked = asked
    session.num_queries = num_queries
    session._since_feedback = int(state["since_feedback"])
    session.rng.bit_generator.state = state["rng"]
    session._terminal_rng.bit_generator.state = state["terminal_rng"]
    saved_rng, rng = state.get("teacher_rng"), getattr(session.teacher, "rng", None)
    if (  # a state of another teacher type, or one saved before it was kept, leaves it alone
        isinstance(saved_rng, dict)
        and isinstance(rng, np.random.Generator)
        and saved_rng.get("bit_generator") == type(rng.bit_generator).__name__
    ):
        rng.bit_generator.state = saved_rng
    saved = state.get("segments")
    if saved is None:  # a checkpoint written before segments were saved
        warnings.warn(
            f"{who}.load_state_dict: the checkpoint holds no recorded segments; queries draw "
            "only from the steps recorded after loading it",
            stacklevel=3,
        )
    elif session.segments.same_layout(saved):
        session.segments.load_state_dict(saved)
