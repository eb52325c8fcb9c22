"""Checkpoints of :class:`agents.graph_q.TransitionGraph`: the vertex table and the transition
ring are saved; edges, counts and in-sample action sets are rebuilt from the ring.

Example:
    >>> import numpy as np
    >>> from agents.graph_q import GraphQConfig, TransitionGraph
    >>> g = TransitionGraph((), np.int64, 2, GraphQConfig(capacity=8))
    >>> _ = g.add(np.int64(0), 1, 1.0, np.int64(1), terminated=True)
    >>> h = TransitionGraph((), np.int64, 2, GraphQConfig(capacity=8))
    >>> load_graph_state(h, graph_state(g))
    >>> h.num_edges
    1
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from pbrl_gym.errors import ConfigError

if TYPE_CHECKING:
    from agents.graph_q import TransitionGraph

__all__ = ["graph_state", "load_graph_state"]


def graph_state(g: TransitionGraph) -> dict[str, Any]:
    """Vertex table and transition ring of ``g``."""
    n = len(g._refs)
    return {
        "obs": g.obs[:n].copy(),
        "q": g.q[:n].copy(),
        "reward": g.reward[:n].copy(),
        "src": g.src[: g.size].copy(),
        "act": g.act[: g.size].copy(),
        "dst": g.dst[: g.size].copy(),
        "terminated": g.terminated[: g.size].copy(),
        "episode_end": g.episode_end[: g.size].copy(),
        "transition_reward": g.transition_reward[: g.size].copy(),
        "pos": g.pos,
        "size": g.size,
        "capacity": g.cfg.capacity,
        "r_min": float(g._r_min),
    }


def load_graph_state(g: TransitionGraph, d: dict[str, Any]) -> None:
    """Restore :func:`graph_state` output into ``g`` (same capacity, shapes and actions).

    Raises:
        ConfigError: If the capacity, the number of actions or the observations' shape or
            dtype differ from ``g``'s.
    """
    saved = (tuple(d["obs"].shape[1:]), np.dtype(d["obs"].dtype), d["q"].shape[1])
    if saved != (g.obs_shape, g.obs_dtype, g.num_actions):
        raise ConfigError(
            f"TransitionGraph.load_state_dict: the checkpoint holds observations of shape "
            f"{saved[0]} and dtype {saved[1]} with {saved[2]} actions; this graph stores shape "
            f"{g.obs_shape} and dtype {g.obs_dtype} with {g.num_actions} actions. Load it into "
            "a graph (an agent) built for the env it was recorded on."
        )
    if int(d["capacity"]) != g.cfg.capacity:
        raise ConfigError(
            f"TransitionGraph.load_state_dict: checkpoint has capacity {d['capacity']}; this "
            f"graph has {g.cfg.capacity}. Build it with the saved config."
        )
    n, size = d["obs"].shape[0], int(d["size"])
    g._alloc = 0
    g._grow(max(n, 1024))
    g.obs[:n], g.q[:n], g.reward[:n] = d["obs"], d["q"], d["reward"]
    g.src[:size], g.act[:size] = d["src"], d["act"]
    g.dst[:size], g.terminated[:size] = d["dst"], d["terminated"]
    g.episode_end[:size] = d["episode_end"]
    g.transition_reward[:size] = d["transition_reward"]
    g.pos, g.size, g._cursor, g._swept = int(d["pos"]), size, -1, 0
    g._refs = [0] * n
    g._edges = [{} for _ in range(n)]
    for s, a, t, term in zip(
        d["src"].tolist(),
        d["act"].tolist(),
        d["dst"].tolist(),
        d["terminated"].tolist(),
        strict=True,
    ):
        g._refs[s] += 1
        g._refs[t] += 1
        succ = g._edges[s].setdefault(a, {})
        succ[(t, term)] = succ.get((t, term), 0) + 1
        g.mask[s, a] = True
    g._ids, g._free, g._vmax = {}, [], [0.0] * n
    recorded = g.reward[:n][g.mask[:n]]  # checkpoints without "r_min": the stored pairs' min
    g._r_min = float(d.get("r_min", recorded.min() if recorded.size else np.inf))
    for vid in range(n):
        if g._refs[vid]:
            g._ids[g._key(g.obs[vid])] = vid
            acts = g._edges[vid]
            g._vmax[vid] = max((float(g.q[vid, a]) for a in acts), default=0.0)
        else:
            g._free.append(vid)
