"""The segments of a long log: joins about ``segment_length`` apart, each segment solved
``segment_overlap`` past its join (no gtsam needed)."""

from __future__ import annotations

import itertools

import numpy as np

from lislam_cli.smoother.segments import Span, spans

S = 1_000_000_000


def test_a_short_log_is_one_segment() -> None:
    stamps = np.arange(0, 170 * S, S // 20, dtype=np.int64)  # 170 s < 1.5 x 120 s
    assert spans(stamps, 120.0, 10.0) == [Span(0, len(stamps), len(stamps))]
    assert spans(stamps[:1], 120.0, 10.0) == [Span(0, 1, 1)]


def test_segments_cover_the_log_once_and_overlap() -> None:
    stamps = np.sort(np.random.default_rng(0).integers(0, 3600 * S, 50_000)).astype(np.int64)
    gap = float(np.max(np.diff(stamps))) * 1e-9
    parts = spans(stamps, 120.0, 10.0)
    assert len(parts) == 30
    assert parts[0].start == 0
    assert parts[-1].keep == parts[-1].stop == len(stamps)
    for a, b in itertools.pairwise(parts):
        assert a.keep == b.start  # kept parts tile the keyframes
        assert a.start < a.keep < a.stop <= b.keep  # solved past the join, not past the next
        past = (stamps[a.stop - 1] - stamps[a.keep]) * 1e-9
        assert 10.0 - gap < past <= 10.0  # the overlap
    lengths = [(stamps[p.keep - 1] - stamps[p.start]) * 1e-9 for p in parts]
    assert 115.0 < min(lengths) <= max(lengths) < 125.0
