"""Reading a Rerun recording back, for the tests of what runs record."""

from __future__ import annotations

import warnings

__all__ = ["read_rrd", "rrd_times"]


def _chunks(path):
    from rerun.chunk import RrdReader

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for chunk in RrdReader(str(path)).stream():
            if not chunk.entity_path.startswith("/__"):
                yield chunk.entity_path.lstrip("/"), chunk.to_record_batch()


def read_rrd(path) -> dict[str, list[float]]:
    """Entity path -> all scalar values logged to it."""
    out: dict[str, list[float]] = {}
    for entity, rb in _chunks(path):
        if "Scalars:scalars" in rb.schema.names:
            vals = [v[0] for v in rb.column("Scalars:scalars").to_pylist()]
            out.setdefault(entity, []).extend(vals)
    return out


def rrd_times(path) -> dict[str, list[tuple[int | None, int | None]]]:
    """Entity path -> the ``(step, eval_step)`` times of its rows (None: not on that timeline),
    sorted (how the rows are split into chunks is up to Rerun's batcher)."""
    out: dict[str, list[tuple[int | None, int | None]]] = {}
    for entity, rb in _chunks(path):
        cols = {n: rb.column(n).to_pylist() if n in rb.schema.names else [None] * rb.num_rows
                for n in ("step", "eval_step")}  # fmt: skip
        out.setdefault(entity, []).extend(zip(cols["step"], cols["eval_step"], strict=True))
    return {
        k: sorted(v, key=lambda t: (t[1] is None, t[1] or 0, t[0] or 0)) for k, v in out.items()
    }
