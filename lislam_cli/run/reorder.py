"""Inputs waiting for their block: a bounded reordering window (``lislam run``).

An input may arrive out of stamp order by at most the reorder window: one older than the
newest stamp seen minus the window is an error (a late ground-truth sample, completed
one pose after its stamp, is skipped and counted instead). Once a block's worth is held,
:meth:`Collector.release` hands over everything older than ``newest - window`` in stamp
order — at equal stamps: true map, IMU, ground truth, landmark frame (the kinds are kept
apart), each kind by arrival — so no later input can precede a released one. Memory is
bounded by the block size.

Inputs come one at a time (checked here) or as arrays (the chunk reader checks their
stamps itself, vectorised, and puts the collector in ``prechecked`` mode; a late truth is
then one older than what was released already).
"""

from __future__ import annotations

import operator
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, TypeVar

import numpy as np
from numpy.typing import NDArray

from lislam_cli.core.events import LandmarkFrame, LandmarkMap, TruthState
from lislam_cli.errors import LogError
from lislam_cli.msgs.ros1 import gather_rows
from lislam_cli.run.truth_batch import TruthArrays

__all__ = ["BLOCK_EVENTS", "Collector", "Released", "gather_spans", "late_error", "take_payloads"]

Array = NDArray[np.float64]
Ints = NDArray[np.int64]
Bytes = NDArray[np.uint8]

BLOCK_EVENTS = 8192  # inputs per block (memory: a few MB)
_MIN = -(2**63)


def _fmt(stamp_ns: int) -> str:
    return f"{stamp_ns // 10**9}.{stamp_ns % 10**9:09d}"


def late_error(path: str, topic: str, stamp: int, newest: int, window_ns: int) -> LogError:
    """The error of an input ``stamp`` that came after ``newest`` (beyond the window)."""
    late = (newest - stamp) * 1e-9
    return LogError(
        f"{path}: topic {topic}: stamp {_fmt(stamp)} goes back {late:.6f} s, "
        f"more than the reorder window {window_ns * 1e-9:g} s"
    )


def take_payloads(
    payload: NDArray[np.uint8], offsets: Ints, sel: NDArray[np.intp]
) -> tuple[NDArray[np.uint8], Ints]:
    """The messages ``sel`` of a batch (message i is ``payload[offsets[i]:offsets[i+1]]``)."""
    return gather_spans(payload, offsets[:-1][sel], (offsets[1:] - offsets[:-1])[sel])


def gather_spans(
    buf: NDArray[np.uint8], starts: Ints, sizes: Ints
) -> tuple[NDArray[np.uint8], Ints]:
    """The byte spans ``buf[starts[i] : starts[i] + sizes[i]]`` as one payload and its offsets."""
    offsets = np.zeros(len(starts) + 1, dtype=np.int64)
    np.cumsum(sizes, out=offsets[1:])
    if len(sizes) and np.all(sizes == sizes[0]):  # one size: a strided take of rows
        return gather_rows(buf, starts, int(sizes[0])).reshape(-1), offsets
    idx = np.repeat(starts - offsets[:-1], sizes) + np.arange(int(offsets[-1]), dtype=np.int64)
    return buf[idx], offsets


@dataclass
class CopyBatch:
    """Copied input messages of one topic, as one payload."""

    topic: str
    msgtype: str
    stamps: Ints
    payload: NDArray[np.uint8]
    offsets: Ints


@dataclass
class Released:
    """One block of inputs in stamp order, by kind."""

    imu_topic: str
    imu_stamps: Ints
    imu_values: Array  # (k, 6): gyro, accel
    frames: list[tuple[str, LandmarkFrame]]
    truths: TruthArrays
    maps: list[tuple[int, LandmarkMap]]
    copies: list[CopyBatch]


T = TypeVar("T", bound=tuple[Any, ...])


_STAMP_SEQ = operator.itemgetter(0, 1)


def _split(items: list[T], bound: int) -> list[T]:
    """Remove and return the items stamped before ``bound``, in (stamp, arrival) order."""
    out = sorted((e for e in items if e[0] < bound), key=_STAMP_SEQ)
    items[:] = [e for e in items if e[0] >= bound]
    return out


@dataclass
class Collector:
    """Inputs waiting for their block (see the module docstring)."""

    window_ns: int
    path: str
    imu_topic: str
    block_events: int = BLOCK_EVENTS
    late_truth: int = 0
    prechecked: bool = False
    _newest: int = _MIN
    _released: int = _MIN  # the bound of the last release
    _seq: int = 0
    _count: int = 0
    _imu_t: list[int] = field(default_factory=list)
    _imu_s: list[int] = field(default_factory=list)
    _imu_v: list[Sequence[float]] = field(default_factory=list)
    _imu_chunks: list[tuple[Ints, Ints, Array]] = field(default_factory=list)
    _frames: list[tuple[int, int, str, LandmarkFrame]] = field(default_factory=list)
    _truths: list[tuple[Ints, Ints, TruthArrays]] = field(default_factory=list)
    _maps: list[tuple[int, int, LandmarkMap]] = field(default_factory=list)
    _copies: list[tuple[int, int, str, str, bytes]] = field(default_factory=list)
    _copy_batches: list[tuple[CopyBatch, Ints]] = field(default_factory=list)
    _copy_runs: list[tuple[Ints, Ints, Ints, Bytes, Ints]] = field(default_factory=list)
    _copy_codes: dict[tuple[str, str], int] = field(default_factory=dict)
    _copy_kinds: list[tuple[str, str]] = field(default_factory=list)

    @property
    def newest(self) -> int:
        return self._newest

    def advance(self, newest: int) -> None:
        """The newest stamp seen (the chunk reader's, after its own check)."""
        self._newest = max(self._newest, newest)

    def _accept(self, stamp: int, topic: str) -> int:
        if not self.prechecked and stamp < self._newest - self.window_ns:
            raise late_error(self.path, topic, stamp, self._newest, self.window_ns)
        self._newest = max(self._newest, stamp)
        self._seq += 1
        self._count += 1
        return self._seq

    def _seqs(self, k: int) -> Ints:
        seqs = np.arange(self._seq + 1, self._seq + 1 + k, dtype=np.int64)
        self._seq += k
        self._count += k
        return seqs

    def accept_run(self, stamps: Ints, topic_of: Callable[[int], str]) -> tuple[Ints, Ints]:
        """Inputs that come one after another, each checked as :meth:`imu` checks one
        (``topic_of(i)`` names input ``i``'s topic in the error): their sequence numbers
        and the newest stamp after each; add them with :meth:`imu_run` and :meth:`copy_run`
        and the collector holds what the inputs one at a time would have left."""
        k = len(stamps)
        newest = np.maximum.accumulate(np.concatenate([[self._newest], stamps]))
        if not self.prechecked:
            before = newest[:-1]
            oldest = np.where(before == _MIN, _MIN, before - self.window_ns)  # no underflow
            late = stamps < oldest
            if late.any():
                i = int(np.argmax(late))
                raise late_error(
                    self.path, topic_of(i), int(stamps[i]), int(before[i]), self.window_ns
                )
        self._newest = int(newest[-1])
        return self._seqs(k), newest[1:]

    def imu_run(self, stamps: Ints, seqs: Ints, values: Array) -> None:
        """IMU samples accepted by :meth:`accept_run`: ``values`` (k, 6)."""
        if len(stamps):
            self._imu_chunks.append((stamps, seqs, values))

    def copy_code(self, topic: str, msgtype: str) -> int:
        """The code of copies of ``topic`` and ``msgtype`` for :meth:`copy_run`."""
        key = (topic, msgtype)
        if key not in self._copy_codes:
            self._copy_codes[key] = len(self._copy_kinds)
            self._copy_kinds.append(key)
        return self._copy_codes[key]

    def copy_run(
        self, stamps: Ints, seqs: Ints, codes: Ints, payload: Bytes, offsets: Ints
    ) -> None:
        """Copies accepted by :meth:`accept_run`, as :meth:`copy` would hold them: message
        i of topic and type ``codes[i]`` (:meth:`copy_code`) is
        ``payload[offsets[i]:offsets[i + 1]]``."""
        if len(stamps):
            self._copy_runs.append((stamps, seqs, codes, payload, offsets))

    def imu(self, topic: str, stamp: int, values: Sequence[float]) -> None:
        """An IMU sample: gyro and accel (6 values)."""
        self._imu_s.append(self._accept(stamp, topic))
        self._imu_t.append(stamp)
        self._imu_v.append(values)

    def imu_batch(self, stamps: Ints, values: Array) -> None:
        """IMU samples (checked by the caller): ``values`` (k, 6)."""
        if len(stamps):
            self._imu_chunks.append((stamps, self._seqs(len(stamps)), values))

    def check(self, topic: str, stamp: int) -> None:
        """LogError for an input older than the window (unless ``prechecked``); the newest
        stamp advanced (a ``/tf`` message whose frames come later: ``frame(checked=True)``)."""
        if not self.prechecked and stamp < self._newest - self.window_ns:
            raise late_error(self.path, topic, stamp, self._newest, self.window_ns)
        self._newest = max(self._newest, stamp)

    def frame(self, topic: str, frame: LandmarkFrame, checked: bool = False) -> None:
        """A landmark frame; ``checked``: its stamp passed :meth:`check` when it arrived."""
        if checked:
            self._seq += 1
            self._count += 1
            seq = self._seq
        else:
            seq = self._accept(frame.stamp_ns, topic)
        self._frames.append((frame.stamp_ns, seq, topic, frame))

    def truth(self, topic: str, truth: TruthState) -> None:
        one = TruthArrays(np.array([truth.stamp_ns]), truth.R[None], truth.v[None], truth.x[None])
        self.truths(one)

    def truths(self, truths: TruthArrays, oldest: Ints | None = None) -> None:
        """Truth samples; those completed too late to be ordered are skipped (older than
        ``oldest``, per sample, when given: the bound when each was completed)."""
        if not len(truths):
            return
        if oldest is None:
            late = truths.stamps < (self._released if self.prechecked else self.oldest)
        else:
            late = truths.stamps < oldest
        if late.any():
            self.late_truth += int(late.sum())
            keep = ~late
            truths = TruthArrays(
                truths.stamps[keep], truths.R[keep], truths.v[keep], truths.x[keep]
            )
        if not len(truths):
            return
        self._newest = max(self._newest, int(truths.stamps.max()))
        self._truths.append((truths.stamps, self._seqs(len(truths)), truths))

    def true_map(self, topic: str, stamp: int, landmarks: LandmarkMap) -> None:
        seq = self._accept(stamp, topic)
        self._maps.append((stamp, seq, landmarks))

    def copy(self, topic: str, stamp: int, msgtype: str, data: bytes) -> None:
        seq = self._accept(stamp, topic)
        self._copies.append((stamp, seq, topic, msgtype, data))

    def copy_batch(self, batch: CopyBatch) -> None:
        """Copies (checked by the caller)."""
        if len(batch.stamps):
            self._copy_batches.append((batch, self._seqs(len(batch.stamps))))

    @property
    def oldest(self) -> int:
        """The oldest stamp an input may have now (``newest - window``)."""
        return max(self._newest - self.window_ns, _MIN)

    @property
    def full(self) -> bool:
        return self._count >= self.block_events

    @property
    def room(self) -> int:
        """How many more inputs fill the block."""
        return self.block_events - self._count

    def would_be_full(self, extra: int) -> bool:
        """Whether ``extra`` more inputs would fill the block."""
        return self._count + extra >= self.block_events

    def release(self, final: bool = False) -> Released:
        """Everything older than ``newest - window`` (everything when ``final``)."""
        bound = 2**63 - 1 if final else self._newest - self.window_ns
        self._released = max(self._released, bound)
        imu_stamps, imu_values = self._release_imu(bound)
        frames = [(e[2], e[3]) for e in _split(self._frames, bound)]
        truths = self._release_truths(bound)
        maps = [(e[0], e[2]) for e in _split(self._maps, bound)]
        copies = self._release_copies(bound)
        self._count = len(self._imu_t) + len(self._frames) + len(self._maps)
        self._count += len(self._copies) + sum(len(c[0]) for c in self._truths)
        self._count += sum(len(c[0]) for c in self._imu_chunks)
        self._count += sum(len(b.stamps) for b, _ in self._copy_batches)
        self._count += sum(len(r[0]) for r in self._copy_runs)
        return Released(self.imu_topic, imu_stamps, imu_values, frames, truths, maps, copies)

    def _release_imu(self, bound: int) -> tuple[Ints, Array]:
        chunks = list(self._imu_chunks)
        if self._imu_t:
            chunks.append(
                (
                    np.array(self._imu_t, dtype=np.int64),
                    np.array(self._imu_s, dtype=np.int64),
                    np.array(self._imu_v, dtype=np.float64).reshape(-1, 6),
                )
            )
        self._imu_t, self._imu_s, self._imu_v, self._imu_chunks = [], [], [], []
        if not chunks:
            return np.zeros(0, dtype=np.int64), np.zeros((0, 6))
        stamps = np.concatenate([c[0] for c in chunks])
        seqs = np.concatenate([c[1] for c in chunks])
        values = np.concatenate([c[2] for c in chunks])
        take = stamps < bound
        if not take.all():
            rest = ~take
            self._imu_chunks = [(stamps[rest], seqs[rest], values[rest])]
        order = np.lexsort((seqs[take], stamps[take]))
        return stamps[take][order], values[take][order]

    def _release_truths(self, bound: int) -> TruthArrays:
        if not self._truths:
            return TruthArrays.empty()
        stamps = np.concatenate([c[0] for c in self._truths])
        seqs = np.concatenate([c[1] for c in self._truths])
        R = np.concatenate([c[2].R for c in self._truths])
        v = np.concatenate([c[2].v for c in self._truths])
        x = np.concatenate([c[2].x for c in self._truths])
        take = stamps < bound
        rest = ~take
        self._truths = []
        if rest.any():
            self._truths = [
                (stamps[rest], seqs[rest], TruthArrays(stamps[rest], R[rest], v[rest], x[rest]))
            ]
        order = np.lexsort((seqs[take], stamps[take]))
        return TruthArrays(stamps[take][order], R[take][order], v[take][order], x[take][order])

    def _release_copies(self, bound: int) -> list[CopyBatch]:
        out: list[CopyBatch] = []
        if self._copy_runs:
            out = self._release_copy_runs(bound)
        else:
            by_topic: dict[str, list[tuple[int, int, str, str, bytes]]] = {}
            for item in _split(self._copies, bound):
                by_topic.setdefault(item[2], []).append(item)
            for topic, items in by_topic.items():
                sizes = np.array([len(i[4]) for i in items], dtype=np.int64)
                offsets = np.zeros(len(items) + 1, dtype=np.int64)
                np.cumsum(sizes, out=offsets[1:])
                payload = np.frombuffer(b"".join(i[4] for i in items), dtype=np.uint8)
                stamps = np.array([i[0] for i in items], dtype=np.int64)
                out.append(CopyBatch(topic, items[0][3], stamps, payload, offsets))
        kept: list[tuple[CopyBatch, Ints]] = []
        for batch, seqs in self._copy_batches:
            take = batch.stamps < bound
            if take.all():
                out.append(batch)
                continue
            sel, rest = np.flatnonzero(take), np.flatnonzero(~take)
            if len(sel):
                p, o = take_payloads(batch.payload, batch.offsets, sel)
                out.append(CopyBatch(batch.topic, batch.msgtype, batch.stamps[sel], p, o))
            p, o = take_payloads(batch.payload, batch.offsets, rest)
            rest_batch = CopyBatch(batch.topic, batch.msgtype, batch.stamps[rest], p, o)
            kept.append((rest_batch, seqs[rest]))
        self._copy_batches = kept
        return out

    def _release_copy_runs(self, bound: int) -> list[CopyBatch]:
        """The copies one at a time and the copy runs released as the copies one at a time
        alone would be: in (stamp, arrival) order, one batch per topic, the topics in the
        order of their first message, each batch of its first message's type."""
        runs = self._copy_runs
        if self._copies:
            items = self._copies
            sizes = np.array([len(i[4]) for i in items], dtype=np.int64)
            offsets = np.zeros(len(items) + 1, dtype=np.int64)
            np.cumsum(sizes, out=offsets[1:])
            codes = np.array([self.copy_code(i[2], i[3]) for i in items], dtype=np.int64)
            runs.append(
                (
                    np.array([i[0] for i in items], dtype=np.int64),
                    np.array([i[1] for i in items], dtype=np.int64),
                    codes,
                    np.frombuffer(b"".join(i[4] for i in items), dtype=np.uint8),
                    offsets,
                )
            )
            self._copies = []
        stamps = np.concatenate([r[0] for r in runs])
        seqs = np.concatenate([r[1] for r in runs])
        codes = np.concatenate([r[2] for r in runs])
        base = np.cumsum([0, *(len(r[3]) for r in runs[:-1])])
        starts = np.concatenate([r[4][:-1] + base[k] for k, r in enumerate(runs)])
        sizes = np.concatenate([np.diff(r[4]) for r in runs])
        payload = np.concatenate([r[3] for r in runs])
        take = stamps < bound
        rest = np.flatnonzero(~take)
        self._copy_runs = []
        if len(rest):
            p, o = gather_spans(payload, starts[rest], sizes[rest])
            self._copy_runs = [(stamps[rest], seqs[rest], codes[rest], p, o)]
        sel = np.flatnonzero(take)
        order = sel[np.lexsort((seqs[sel], stamps[sel]))]
        kinds = self._copy_kinds
        topic_index = {t: k for k, t in enumerate(dict.fromkeys(t for t, _ in kinds))}
        topic_of = np.array([topic_index[t] for t, _ in kinds], dtype=np.int64)
        topics = topic_of[codes[order]]
        found, first = np.unique(topics, return_index=True)
        out = []
        for t in found[np.argsort(first)].tolist():
            rows = order[topics == t]
            p, o = gather_spans(payload, starts[rows], sizes[rows])
            topic, msgtype = kinds[int(codes[rows[0]])]
            out.append(CopyBatch(topic, msgtype, stamps[rows], p, o))
        return out
