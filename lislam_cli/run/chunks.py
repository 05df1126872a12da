"""``lislam run``'s fastest read: an indexed MCAP file, ROS 1 or sqlite3 bag, a chunk at a time.

For each chunk (``logs.mcap_index``): the header stamps of every wanted message are read at
once and checked against the reorder window (in file order, as the message reader's
collector does); then the fixed-layout messages — IMU samples, PoseStamped ground truth
and its Vector3Stamped velocity — are decoded as arrays, their copies gathered as one
payload; landmark frames and everything else are decoded one by one (the project's
``LandmarkArray`` from its bytes, other types by rosbags). A message that is not plainly
sound (another layout, a non-finite value) takes the message-by-message path, which
names what is wrong. Every input of a role with a ``std_msgs/Header`` qualifies, and the
``/tf`` of tag transforms (its messages' first stamps checked with the others, their
transforms read from the bytes: ``msgs.tf_landmarks.tf_items_cdr``); a log whose ground
truth is ``/tf`` is read by :class:`run.read.Read`. A ROS 2 sqlite3 bag
(``logs.db3_index``: batches of rows of one SQL query) is read as an MCAP file's chunks.

An indexed ROS 1 bag (``logs.bag_index``) is read the same way with the ROS 1 decoders
(``msgs.ros1``; copies converted to CDR), but its inputs go to the collector in file
order (runs of IMU and ground-truth messages at once), with a block released at the
message where the message path releases it, and each pose's truth handed over when the
next pose arrives (as ``groundtruth.TruthAssembler`` does): the output is that of the
message path, to the byte.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from lislam_cli.core import so3
from lislam_cli.errors import LogError
from lislam_cli.logs.bag_index import ChunkedBag
from lislam_cli.logs.db3_index import ChunkedDb3
from lislam_cli.logs.mcap_index import Chunk, ChunkedMcap
from lislam_cli.logs.read import LogReader
from lislam_cli.msgs import conversions, ros1, typestore
from lislam_cli.msgs import decode as fastdecode
from lislam_cli.run.groundtruth import body_poses_from_msg
from lislam_cli.run.inputs import MAX_ACCEL, MAX_GYRO
from lislam_cli.run.read import Feed, Read
from lislam_cli.run.reorder import CopyBatch, gather_spans, late_error
from lislam_cli.run.topics import ResolvedTopics
from lislam_cli.run.truth_batch import TruthArrays

__all__ = ["ChunkRead", "chunk_readable"]

Ints = NDArray[np.int64]
_IMU, _FRAMES, _POSE, _VELOCITY, _OTHER, _TF = 0, 1, 2, 3, 4, 5
_MIN = -(2**63)
_CDR_LE = np.array([0, 1, 0, 0], dtype=np.uint8)


def chunk_readable(topics: ResolvedTopics, msgtypes: dict[str, str]) -> bool:
    """Whether every input topic's type starts with a header, or is the ``/tf`` of tag
    transforms (not also the ground truth)."""
    return all(
        typestore.normalize_msgtype(msgtypes[t]) != typestore.TF_MESSAGE
        or (role == "landmarks" and t != topics.ground_truth_pose)
        for t, role in topics.roles().items()
    )


def _runs(at: Ints) -> tuple[list[int], list[int], list[int]]:
    """For sorted ``at``: each distinct value and the range of rows it spans."""
    values, first, counts = np.unique(at, return_index=True, return_counts=True)
    return values.tolist(), first.tolist(), (first + counts).tolist()


def _gather(buf: NDArray[np.uint8], starts: Ints, size: int) -> NDArray[np.uint8]:
    """Rows ``buf[starts[i] : starts[i] + size]`` (k, size)."""
    return ros1.gather_rows(buf, starts, size)


def _fixed(
    buf: NDArray[np.uint8], starts: Ints, sizes: Ints, body: int
) -> tuple[NDArray[np.uint8], int] | None:
    """The messages as rows and the offset of their body, if all share one layout: one
    size, one frame_id length, a header followed by ``body`` bytes (8-aligned)."""
    if not len(starts) or not np.all(sizes == sizes[0]) or sizes[0] < 16:
        return None
    rows = _gather(buf, starts, int(sizes[0]))
    length = rows[:, 12:16].copy().view("<u4")[:, 0]
    if not np.all(length == length[0]) or length[0] < 1:
        return None
    end = 16 + int(length[0])
    first = end + (-(end - 4)) % 8
    if first + body != rows.shape[1] or not np.all(rows[:, end - 1] == 0):
        return None
    return rows, first


def _f64(rows: NDArray[np.uint8], at: int, n: int) -> NDArray[np.float64]:
    return rows[:, at : at + 8 * n].copy().view("<f8").astype(np.float64)


@dataclass(frozen=True, eq=False)
class _Wanted:
    """The messages of a chunk lislam reads: where their bytes are, and their kind."""

    buffer: NDArray[np.uint8]
    channel: Ints
    start: Ints
    size: Ints
    log_time: Ints
    code: Ints

    def raw(self, j: int) -> bytes:
        return self.buffer[int(self.start[j]) : int(self.start[j] + self.size[j])].tobytes()


@dataclass(frozen=True, eq=False)
class _Copies:
    """The CDR copies of a chunk's ground-truth messages: message j's bytes are
    ``payload[start[j] : start[j] + size[j]]``."""

    payload: NDArray[np.uint8]
    start: Ints
    size: Ints


class _RunFeed:
    """A ROS 1 chunk's IMU samples and ground-truth copies, a run of messages at a time,
    into the collector as the messages one by one would go (see ``ChunkRead._ros1_chunk``)."""

    def __init__(
        self,
        owner: ChunkRead,
        m: _Wanted,
        stamps: Ints,
        imu: tuple[Ints, NDArray[np.float64]],
        copies: _Copies,
        emit: tuple[Ints, Ints],
    ) -> None:
        self.c = owner.collector
        self.m, self.stamps, self.copies = m, stamps, copies
        self.emit_lo, self.emit_hi = emit  # the truths each message hands over
        self.imu_row, self.imu_values = imu
        self.topic = owner.topic
        self.codes = np.full(len(owner.code), -1, dtype=np.int64)  # channel -> copy code
        for cid, kind in owner.copy_kinds.items():
            self.codes[cid] = self.c.copy_code(owner.topic[cid], kind)
        self.window_ns = owner.window_ns

    def feed(self, a: int, b: int, rows: list[Ints], bounds: list[Ints]) -> int:
        """Messages ``a`` to ``b - 1`` (IMU samples and ground truth, in file order); the
        truths their poses hand over added to ``rows``, with the collector's bounds when
        each was handed over; how many truths that is."""
        m, st = self.m, self.stamps[a:b]
        channel = m.channel[a:b]
        seqs, newest = self.c.accept_run(st, lambda i: self.topic[int(channel[i])])
        is_imu = m.code[a:b] == _IMU
        at = np.flatnonzero(is_imu)
        if len(at):
            self.c.imu_run(st[at], seqs[at], self.imu_values[self.imu_row[a + at]])
        if len(at) == b - a:
            return 0
        other = np.flatnonzero(~is_imu)
        j = a + other
        payload, offsets = gather_spans(
            self.copies.payload, self.copies.start[j], self.copies.size[j]
        )
        self.c.copy_run(st[other], seqs[other], self.codes[channel[other]], payload, offsets)
        lo, hi = self.emit_lo[j], self.emit_hi[j]
        count = hi - lo
        has = count > 0
        if not has.any():
            return 0
        lo, hi, count = lo[has], hi[has], count[has]
        total = int(count.sum())
        ends = np.cumsum(count)
        rows.append(np.repeat(lo - (ends - count), count) + np.arange(total, dtype=np.int64))
        after = newest[other[has]]
        oldest = np.where(after == _MIN, _MIN, after - self.window_ns)  # no underflow
        bounds.append(np.repeat(oldest, count))
        return total


class ChunkRead:
    """Reads the chunks of one file into the collector (see the module docstring)."""

    def __init__(
        self, chunked: ChunkedMcap | ChunkedBag | ChunkedDb3, reader: LogReader, read: Read
    ) -> None:
        self.chunked = chunked
        self.ros1 = isinstance(chunked, ChunkedBag)  # ROS 1 bytes, not CDR
        if self.ros1:  # the bytes of every message are at hand: batch the truth
            read.batch_truth = read.pose_stamped_truth
        self.reader = reader
        self.read = read
        self.feed: Feed = read.feed
        self.collector = read.collector
        self.inputs = read.inputs
        topics = read.topics
        roles = topics.roles()
        self.window_ns = read.window_ns
        self.offset_ns = self.inputs.offset_ns
        size = max(chunked.channels, default=0) + 1
        self.code = np.full(size, -1, dtype=np.int64)
        self.topic: dict[int, str] = {}
        self.msgtype: dict[int, str] = {}
        self.copy_kinds: dict[int, str] = {}  # the type of each ground-truth copy
        for cid, (topic, msgtype) in chunked.channels.items():
            if topic not in roles:
                continue
            # the type the log reader decodes the topic with (a channel may name no schema)
            known = read.infos[topic].msgtype if topic in read.infos else msgtype
            self.topic[cid], self.msgtype[cid] = topic, typestore.normalize_msgtype(known)
            role = roles[topic]
            if role == "imu":
                self.code[cid] = _IMU
            elif role == "landmarks" and self.msgtype[cid] == typestore.TF_MESSAGE:
                self.code[cid] = _TF
            elif role == "landmarks":
                self.code[cid] = _FRAMES
            elif read.batch_truth and topic == topics.ground_truth_pose:
                self.code[cid] = _POSE
            elif read.batch_truth and topic == topics.ground_truth_velocity:
                self.code[cid] = _VELOCITY
            else:
                self.code[cid] = _OTHER
            if self.code[cid] == _POSE:
                self.copy_kinds[cid] = typestore.POSE_STAMPED
            elif self.code[cid] == _VELOCITY:
                self.copy_kinds[cid] = self.msgtype[cid]

    def all(
        self, counts: dict[str, int], total: int, progress: Callable[[int, int], None] | None
    ) -> int:
        """Read every chunk; the number of messages read."""
        self.collector.prechecked = not self.ros1  # a ROS 1 bag: the collector checks
        done = 0
        for chunk, _ in self.chunked.chunks():
            done += self._chunk(chunk, counts)
            if progress is not None:
                progress(done, total)
        return done

    def _chunk(self, chunk: Chunk, counts: dict[str, int]) -> int:
        channel = chunk.channel
        inside = channel < len(self.code)
        code = np.where(inside, self.code[np.where(inside, channel, 0)], -1)
        w = np.flatnonzero(code >= 0)
        if not len(w):
            return 0
        m = _Wanted(
            chunk.buffer, channel[w], chunk.start[w], chunk.size[w], chunk.log_time[w], code[w]
        )
        for cid, n in zip(*np.unique(m.channel, return_counts=True), strict=True):
            counts[self.topic[int(cid)]] += int(n)
        if self.ros1:
            self._ros1_chunk(m)
            return len(w)
        stamps = self._check(m)
        self._imu(m, stamps)
        self._truth(m, stamps)
        one_by_one = (m.code == _FRAMES) | (m.code == _OTHER) | (m.code == _TF)
        for j in np.flatnonzero(one_by_one).tolist():
            self._one(m, j)
        if self.read.batcher is not None:
            self.collector.truths(self.read.batcher.complete())
        if self.collector.full:
            self.read.release()
        return len(w)

    def _ros1_chunk(self, m: _Wanted) -> None:
        """A ROS 1 chunk: decoded as arrays, then fed to the collector in the order (and
        with the block releases) of the message path, so that the output is the same to
        the byte: IMU samples, copies, and each pose's truth when the next pose arrives
        (as ``groundtruth.TruthAssembler`` completes it). Runs of IMU and ground-truth
        messages go in at once (``Collector.accept_run``: the checks, sequence numbers and
        bounds the messages one by one would get), ended by every other message and at
        each message after which the message path releases a block."""
        stamps = ros1.header_stamps(m.buffer, m.start, m.size)
        c = self.collector
        imu_row = np.full(len(m.code), -1, dtype=np.int64)  # each message's IMU row, if fast
        imu_values = np.zeros((0, 6))
        sel = np.flatnonzero(m.code == _IMU)
        if len(sel):
            values = self._imu_values(m, sel, stamps)
            if values is not None:
                g, a = np.abs(values[:, :3]), np.abs(values[:, 3:])
                if np.all(g <= MAX_GYRO) and np.all(a <= MAX_ACCEL):  # NaN fails too
                    imu_row[sel] = np.arange(len(sel))
                    imu_values = values
        copies = self._truth_ros1(m, stamps)
        poses = np.flatnonzero(m.code == _POSE)
        n = len(m.code)
        emit_lo, emit_hi = np.zeros(n, dtype=np.int64), np.zeros(n, dtype=np.int64)
        truths = None
        if self.read.batcher is not None and len(poses):
            truths = self.read.batcher.complete()
            newest = np.maximum.accumulate(stamps[poses])
            at = np.searchsorted(newest, truths.stamps, side="right")
            by, first, ends = _runs(at)
            emit_lo[poses[by]] = first  # the pose that hands each truth over
            emit_hi[poses[by]] = ends
        rows: list[Ints] = []  # truths handed over, not yet given to the collector
        bounds: list[Ints] = []  # the collector's oldest stamp when each was handed over
        pending = 0  # how many rows those are

        def flush() -> None:
            nonlocal pending
            if rows and truths is not None:
                sel = np.concatenate(rows)
                batch = TruthArrays(truths.stamps[sel], truths.R[sel], truths.v[sel], truths.x[sel])
                c.truths(batch, np.concatenate(bounds))
            rows.clear()
            bounds.clear()
            pending = 0

        # runs of IMU samples and ground truth go in at once; each other message, and each
        # point where the message path releases a block, ends a run
        simple = (m.code == _POSE) | (m.code == _VELOCITY) | (imu_row >= 0)
        breaks = np.append(np.flatnonzero(~simple), n)  # where each run ends
        handed = emit_hi - emit_lo  # truths each pose hands over
        run = _RunFeed(self, m, stamps, (imu_row, imu_values), copies, (emit_lo, emit_hi))
        j = 0
        while j < n:
            if simple[j]:
                end = int(breaks[np.searchsorted(breaks, j)])
                grown = np.cumsum(1 + handed[j:end])  # inputs the run adds, message by message
                k = int(np.searchsorted(grown, c.room - pending))  # the first to fill
                stop = j + k + 1 if k < len(grown) else end
                pending += run.feed(j, stop, rows, bounds)
                j = stop
            else:
                flush()  # the generic path may release a block
                self._one(m, j)
                j += 1
            if c.would_be_full(pending):
                flush()
                if c.full:
                    self.read.flush_tf(c.oldest)
                    self.feed.process(c.release())
        flush()

    def _truth_ros1(self, m: _Wanted, stamps: Ints) -> _Copies:
        """A ROS 1 chunk's ground truth to the batcher; the CDR copies by message."""
        n = len(m.code)
        start, size = np.zeros(n, dtype=np.int64), np.zeros(n, dtype=np.int64)
        parts: list[NDArray[np.uint8]] = []
        base = 0
        for kind in (_POSE, _VELOCITY):
            sel = np.flatnonzero(m.code == kind)
            if not len(sel):
                continue
            found = self._truth_values(m, sel, stamps, kind)
            if found is None:
                values, rows = self._truth_one_by_one(m, sel, kind)
                lengths = np.array([len(r) for r in rows], dtype=np.int64)
                offsets = np.concatenate([[0], np.cumsum(lengths)])
                payload = np.frombuffer(b"".join(rows), dtype=np.uint8)
            else:
                values, payload, offsets = found
            batcher = self.read.batcher
            if batcher is None:
                batcher = self.read.batcher = self.inputs.pose_batcher(int(stamps[sel[0]]))
            if kind == _POSE:
                batcher.add_poses(stamps[sel], values)
            else:
                batcher.add_velocities(stamps[sel], values)
            start[sel] = offsets[:-1] + base
            size[sel] = np.diff(offsets)
            parts.append(payload.reshape(-1))
            base += len(parts[-1])
        payload = np.concatenate(parts) if parts else np.zeros(0, dtype=np.uint8)
        return _Copies(payload, start, size)

    def _truth_one_by_one(
        self, m: _Wanted, sel: Ints, kind: int
    ) -> tuple[NDArray[np.float64], list[bytes]]:
        """Values and CDR copies of ground-truth messages decoded by rosbags (the
        generic decoder names what is wrong)."""
        values, rows = [], []
        for j in sel.tolist():
            cid = int(m.channel[j])
            topic, msgtype = self.topic[cid], self.msgtype[cid]
            message = self.reader.decode(topic, msgtype, int(m.log_time[j]), m.raw(j))
            try:
                if kind == _POSE:
                    (pose,) = body_poses_from_msg(msgtype, message.msg)
                    q = so3.to_quaternion_xyzw(pose.rotation)
                    values.append([*pose.position.tolist(), *q.tolist()])
                    if pose.stamp_ns != int(self._stamp_of(m, j)):
                        raise LogError("header stamp out of range")
                else:
                    v = conversions.velocity_from_msg(message.msg)
                    values.append(v.velocity.tolist())
            except LogError as err:
                raise LogError(f"{self.read.path}: topic {topic}: {err}") from err
            kindname = typestore.POSE_STAMPED if kind == _POSE else msgtype
            rows.append(bytes(typestore.typestore().serialize_cdr(message.msg, kindname)))
        return np.array(values, dtype=np.float64).reshape(len(sel), -1), rows

    def _stamp_of(self, m: _Wanted, j: int) -> int:
        return int(ros1.header_stamps(m.buffer, m.start[j : j + 1], m.size[j : j + 1])[0])

    def _check(self, m: _Wanted) -> Ints:
        """Header stamps (``_MIN`` where none); LogError for one beyond the window."""
        if self.ros1:
            stamps = ros1.header_stamps(m.buffer, m.start, m.size)
            ok = stamps != _MIN
        else:
            ok = m.size >= 16
            heads = _gather(m.buffer, np.where(ok, m.start, 0), 16)
            ok &= np.all(heads[:, :4] == _CDR_LE, axis=1)
            sec = heads[:, 4:8].copy().view("<i4")[:, 0].astype(np.int64)
            nsec = heads[:, 8:12].copy().view("<u4")[:, 0].astype(np.int64)
            ok &= nsec < 1_000_000_000
            stamps = np.where(ok, sec * 1_000_000_000 + nsec, _MIN)
            tf = m.code == _TF
            if tf.any():  # a TFMessage: its first transform's stamp (none: not checked)
                stamps = np.where(tf, self._tf_stamps(m, tf), stamps)
                ok = np.where(tf, stamps != _MIN, ok)
        frames = (m.code == _FRAMES) | (m.code == _TF)
        stamps = np.where(ok & frames, stamps + self.offset_ns, stamps)
        newest = self.collector.newest
        prior = np.maximum.accumulate(np.concatenate([[newest], stamps]))
        before = prior[:-1]
        oldest = np.where(before == _MIN, _MIN, before - self.window_ns)  # no underflow
        late = ok & (stamps < oldest)
        if late.any():
            j = int(np.argmax(late))
            topic = self.topic[int(m.channel[j])]
            raise late_error(
                str(self.read.path), topic, int(stamps[j]), int(prior[j]), self.window_ns
            )
        self.collector.advance(int(prior[-1]))
        return stamps

    @staticmethod
    def _tf_stamps(m: _Wanted, tf: NDArray[np.bool_]) -> Ints:
        """The first transform's header stamp of each CDR ``TFMessage`` (``_MIN``: none)."""
        ok = tf & (m.size >= 16)
        heads = _gather(m.buffer, np.where(ok, m.start, 0), 16)
        ok &= np.all(heads[:, :4] == _CDR_LE, axis=1)
        count = heads[:, 4:8].copy().view("<u4")[:, 0]
        sec = heads[:, 8:12].copy().view("<i4")[:, 0].astype(np.int64)
        nsec = heads[:, 12:16].copy().view("<u4")[:, 0].astype(np.int64)
        ok &= (count > 0) & (nsec < 1_000_000_000)
        return np.where(ok, sec * 1_000_000_000 + nsec, _MIN)

    def _imu(self, m: _Wanted, stamps: Ints) -> None:
        sel = np.flatnonzero(m.code == _IMU)
        if not len(sel):
            return
        values = self._imu_values(m, sel, stamps)
        if values is not None:
            g, a = np.abs(values[:, :3]), np.abs(values[:, 3:])
            if np.all(g <= MAX_GYRO) and np.all(a <= MAX_ACCEL):  # NaN fails too
                self.collector.imu_batch(stamps[sel], values)
                return
        for j in sel.tolist():  # one by one: the generic path names what is wrong
            self._one(m, j)

    def _imu_values(self, m: _Wanted, sel: Ints, stamps: Ints) -> NDArray[np.float64] | None:
        """The IMU messages' ``(gyro, accel)`` rows if all share the fixed layout."""
        if self.ros1:
            found = ros1.imu(m.buffer, m.start[sel], m.size[sel])
            return None if found is None else found[1]
        fixed = _fixed(m.buffer, m.start[sel], m.size[sel], 8 * 37)
        if fixed is None or not np.all(stamps[sel] != _MIN):
            return None
        rows, first = fixed
        return np.concatenate([_f64(rows, first + 104, 3), _f64(rows, first + 200, 3)], 1)

    def _truth_values(
        self, m: _Wanted, sel: Ints, stamps: Ints, kind: int
    ) -> tuple[NDArray[np.float64], NDArray[np.uint8], Ints] | None:
        """Values, CDR payload and offsets of ground-truth messages of the fixed layout."""
        if self.ros1:
            decode = ros1.pose_stamped if kind == _POSE else ros1.vector3_stamped
            found = decode(m.buffer, m.start[sel], m.size[sel])
            if found is None:
                return None
            payload, offsets = found[0].cdr()
            return found[1], payload, offsets
        body, n = (56, 7) if kind == _POSE else (24, 3)
        fixed = _fixed(m.buffer, m.start[sel], m.size[sel], body)
        if fixed is None or not np.all(stamps[sel] != _MIN):
            return None
        values = _f64(fixed[0], fixed[1], n)
        good = np.all(np.isfinite(values), axis=1)
        if kind == _POSE:
            good &= np.einsum("ij,ij->i", values[:, 3:], values[:, 3:]) > 0.0
        if not good.all():
            return None
        payload, offsets = gather_spans(m.buffer, m.start[sel], m.size[sel])
        return values, payload, offsets

    def _truth(self, m: _Wanted, stamps: Ints) -> None:
        for kind in (_POSE, _VELOCITY):
            sel = np.flatnonzero(m.code == kind)
            if not len(sel):
                continue
            found = self._truth_values(m, sel, stamps, kind)
            cid = int(m.channel[sel[0]])
            topic, msgtype = self.topic[cid], self.msgtype[cid]
            if found is None:
                add = self.read.pose if kind == _POSE else self.read.velocity
                for j in sel.tolist():
                    add(topic, msgtype, int(m.log_time[j]), m.raw(j))
                continue
            values, payload, offsets = found
            batcher = self.read.batcher
            if batcher is None:
                batcher = self.read.batcher = self.inputs.pose_batcher(int(stamps[sel[0]]))
            if kind == _POSE:
                batcher.add_poses(stamps[sel], values)
            else:
                batcher.add_velocities(stamps[sel], values)
            self.collector.copy_batch(CopyBatch(topic, msgtype, stamps[sel], payload, offsets))

    def _one(self, m: _Wanted, j: int) -> None:
        """Message ``j`` the message-by-message way."""
        cid, log_time = int(m.channel[j]), int(m.log_time[j])
        topic, msgtype = self.topic[cid], self.msgtype[cid]
        raw = m.raw(j)
        if msgtype == typestore.LANDMARK_ARRAY and self.read.topics.landmarks == topic:
            frame = ros1.landmark_array(raw) if self.ros1 else fastdecode.landmark_array(raw)
            if frame is not None:
                try:
                    converted = self.inputs.landmark_frame(frame)
                except LogError as err:
                    raise LogError(f"{self.read.path}: topic {topic}: {err}") from err
                if converted is not None:
                    self.collector.frame(topic, converted)
                return
        if m.code[j] == _TF and not self.ros1 and self.read.tf_fast(topic, raw):
            return
        if msgtype == typestore.IMU and self.read.topics.imu == topic and not self.ros1:
            fast = fastdecode.imu(raw, MAX_GYRO, MAX_ACCEL)
            if fast is not None:
                self.collector.imu(topic, fast[0], fast[1])
                return
        message = self.reader.decode(topic, msgtype, log_time, raw)
        # copies of ROS 1 messages are serialised to CDR from the decoded message
        self.read.generic(message, self.read.roles[topic], None if self.ros1 else raw)
