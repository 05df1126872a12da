"""A long log smoothed in overlapping segments, joined consistently (``docs/smoother.md``).

Memory and time of one batch solve grow with the log, and GTSAM's factorisation with
more than the log (``docs/smoother.md``, "Time and memory"), so a log longer than 1.5
``segment_length`` is cut at joins about ``segment_length`` apart. Segment ``m`` solves
its keyframes from its join to ``segment_overlap`` past the next join and keeps those up
to the next join; segment ``m + 1`` starts at that join with the state there held at
segment ``m``'s solution (continuity: the join is smoothed on both sides), priors on the
landmarks it sees again and on the calibration from segment ``m``'s marginal
covariances (what the earlier log knew of them). The first segment holds the gauge and
finds the time offset; the last one's map and calibration are the result's.

This module needs numpy only; the priors are made in ``smoother.graph`` (``Anchor``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ["Span", "spans"]

Ints = NDArray[np.int64]


@dataclass(frozen=True)
class Span:
    """Keyframes ``[start, stop)`` solved; ``[start, keep)`` kept (``keep <= stop``)."""

    start: int
    keep: int
    stop: int


def spans(stamps: Ints, length_s: float, overlap_s: float) -> list[Span]:
    """The segments of keyframe stamps ``stamps`` (one span when the log is short)."""
    n = len(stamps)
    duration = (int(stamps[-1]) - int(stamps[0])) * 1e-9 if n else 0.0
    count = max(1, round(duration / length_s)) if duration > 1.5 * length_s else 1
    if count == 1:
        return [Span(0, n, n)]
    bounds = stamps[0] + np.arange(1, count) * ((int(stamps[-1]) - int(stamps[0])) / count)
    joins = [0, *np.searchsorted(stamps, bounds.astype(np.int64)).tolist(), n]
    out = []
    for m in range(count):
        keep = int(joins[m + 1])
        over = int(stamps[min(keep, n - 1)]) + round(overlap_s * 1e9)
        stop = n if m == count - 1 else max(keep + 1, int(np.searchsorted(stamps, over, "right")))
        out.append(Span(int(joins[m]), keep, min(stop, n)))
    return out
