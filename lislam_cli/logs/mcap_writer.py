"""A fast MCAP writer: messages come in numpy batches, chunks are built vectorised.

``mcap.writer.Writer`` spends about 5 µs of Python per message; :class:`FastMcapWriter`
builds a chunk's message records, its message indexes and the statistics with numpy
operations over all the chunk's messages at once (no Python loop per message), so that
writing costs a fraction of a microsecond per message plus the lz4 compression; the
messages' bytes are copied into the chunk by one compiled loop (numba, when installed).

The layout follows ``mcap.writer.Writer`` (mcap 1.x, ``IndexType.ALL``, CRCs on) record
for record (https://mcap.dev/spec): schemas and channels go into the chunk stream where
they are registered, a chunk is closed after the record that takes it past ``chunk_size``
bytes, each chunk is followed by one message index per channel (in the order the channels
first appear in it), metadata records are written at once (before the chunk in progress),
and the summary repeats the schemas and channels and holds the statistics, the chunk and
metadata indexes (and an empty attachment index group) and the summary offsets. Given the
same messages in log-time order and the same sequence numbers, the bytes are those of
``mcap.writer.Writer``. The data section CRC is 0 unless ``data_crc=True`` (the mcap
writer's default; readers skip a zero CRC).

Ordering: the messages buffered since the last flush are merged in log-time order, ties in
the order they were added (a stable sort), so the output depends only on the calls made.
A channel's (and its schema's) record is moved ahead of the first message of the channel
when the merge puts one earlier than the registration. :meth:`FastMcapWriter.add_message`
writes the full chunks once the buffer holds more than ``chunk_size`` bytes (memory stays
bounded); batches stay buffered until :meth:`~FastMcapWriter.flush` or
:meth:`~FastMcapWriter.finish`, so that the batches of several channels are merged.

Sequence numbers are those given; by default 0 (as ``mcap.writer.Writer``, whose
``sequence`` defaults to 0), or counted per channel from 0 in the order the messages are
added with ``count_sequences=True``.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import IO, Literal, Self

import lz4.frame  # type: ignore[import-untyped]
import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from numpy.typing import NDArray

from lislam_cli.core import jit
from lislam_cli.errors import OutputError

__all__ = ["MAGIC", "FastMcapWriter"]

MAGIC = b"\x89MCAP0\r\n"

_HEADER, _FOOTER, _SCHEMA, _CHANNEL, _MESSAGE, _CHUNK = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06
_MESSAGE_INDEX, _CHUNK_INDEX, _ATTACHMENT_INDEX, _STATISTICS = 0x07, 0x08, 0x0A, 0x0B
_METADATA, _METADATA_INDEX, _SUMMARY_OFFSET, _DATA_END = 0x0C, 0x0D, 0x0E, 0x0F

#: A message record: opcode, length, channel id, sequence, log time, publish time, data.
_MESSAGE_HEAD = np.dtype(
    [
        ("opcode", "u1"),
        ("length", "<u8"),
        ("channel_id", "<u2"),
        ("sequence", "<u4"),
        ("log_time", "<u8"),
        ("publish_time", "<u8"),
    ]
)
_HEAD = _MESSAGE_HEAD.itemsize  # 31
_MAX_ID = 0xFFFF
_MAX_SEQUENCE = 0xFFFFFFFF
_MAX_TIME = 2**64 - 1
#: Per-length copies while a chunk has at most this many distinct message sizes (beyond,
#: one gather whose index arrays take 24 bytes per byte copied).
_MAX_SIZE_GROUPS = 256

Compression = Literal["lz4", "none"]

I64 = NDArray[np.int64]
U64 = NDArray[np.uint64]
U8 = NDArray[np.uint8]


def _string(value: str) -> bytes:
    data = value.encode()
    return struct.pack("<I", len(data)) + data


def _str_map(values: Mapping[str, str]) -> bytes:
    body = b"".join(_string(k) + _string(v) for k, v in values.items())
    return struct.pack("<I", len(body)) + body


def _record(opcode: int, body: bytes) -> bytes:
    return struct.pack("<BQ", opcode, len(body)) + body


@dataclass(frozen=True)
class _Batch:
    """Buffered messages: per-message fields and their bytes in ``payload``."""

    channel: NDArray[np.uint16]
    log_time: U64
    publish_time: U64
    sequence: NDArray[np.uint32]
    payload: U8
    start: I64
    length: I64

    @property
    def count(self) -> int:
        return len(self.channel)


@dataclass(frozen=True)
class _Extra:
    """A schema or channel record waiting for the chunk stream."""

    position: int  # messages buffered before it was registered
    record: bytes
    channel_id: int  # 0 for a schema


@dataclass(frozen=True)
class _ChunkIndex:
    start_time: int
    end_time: int
    offset: int
    length: int
    index_offsets: tuple[tuple[int, int], ...]
    index_length: int
    compression: str
    compressed_size: int
    uncompressed_size: int


def _exclusive_cumsum(values: I64) -> I64:
    out = np.zeros(len(values), dtype=np.int64)
    if len(values) > 1:
        np.cumsum(values[:-1], out=out[1:])
    return out


def _gather(payload: U8, start: I64, length: I64) -> U8:
    """The bytes of the messages (``start``, ``length``) in ``payload``, concatenated."""
    total = int(length.sum())
    out = np.empty(total, dtype=np.uint8)
    _copy_into(out, _exclusive_cumsum(length), payload, start, length)
    return out


#: From this many spans on, the compiled copy (below it numpy's strided copies cost less).
_COMPILED_COPY_FROM = 64


def _copy_spans(out: U8, dst: I64, payload: U8, start: I64, length: I64) -> None:
    """The copy of :func:`_copy_into`, a loop for numba (one slice assignment per span)."""
    for i in range(len(length)):
        n = length[i]
        out[dst[i] : dst[i] + n] = payload[start[i] : start[i] + n]


def _copy_into(out: U8, dst: I64, payload: U8, start: I64, length: I64) -> None:
    """``out[dst[i]:dst[i]+length[i]] = payload[start[i]:start[i]+length[i]]`` for all i."""
    if len(length) == 0:
        return
    if jit.HAVE_NUMBA and len(length) >= _COMPILED_COPY_FROM:
        ends = dst + length, start + length
        if (
            int(length.min()) < 0
            or int(dst.min()) < 0
            or int(start.min()) < 0
            or int(ends[0].max()) > len(out)
            or int(ends[1].max()) > len(payload)
        ):
            raise IndexError("a span outside its buffer")  # numba does not check bounds
        kernel = jit.compile_once("mcap span copy", lambda: _copy_spans, (Path(__file__),))
        kernel(out, dst, payload, start, length)
        return
    sizes, group = np.unique(length, return_inverse=True)
    if len(sizes) <= _MAX_SIZE_GROUPS:
        # one strided copy per distinct size: rows of a sliding window over the buffers
        order = np.argsort(group, kind="stable")
        bounds = np.searchsorted(group[order], np.arange(len(sizes) + 1))
        for g, size in enumerate(sizes.tolist()):
            if size == 0:
                continue
            rows = order[bounds[g] : bounds[g + 1]] if len(sizes) > 1 else slice(None)
            target = sliding_window_view(out, size, writeable=True)
            target[dst[rows]] = sliding_window_view(payload, size)[start[rows]]
        return
    total = int(length.sum())
    if total == 0:
        return
    first = np.repeat(_exclusive_cumsum(length), length)
    within = np.arange(total, dtype=np.int64) - first
    out[np.repeat(dst, length) + within] = payload[np.repeat(start, length) + within]


class FastMcapWriter:
    """An MCAP writer for batches of messages (numpy arrays); see the module docstring.

    >>> with FastMcapWriter(file, profile="ros2", library="lislam") as out:  # doctest: +SKIP
    ...     sid = out.register_schema("std_msgs/msg/String", "ros2msg", b"string data")
    ...     cid = out.register_channel("/chatter", "cdr", sid, {})
    ...     out.add_fixed(cid, log_times, rows)  # rows: uint8 array (k, size)

    Errors (bad arguments, the file object failing) raise
    :class:`~lislam_cli.errors.OutputError` naming ``name`` (default: the file's name).
    """

    def __init__(
        self,
        fileobj: IO[bytes],
        *,
        profile: str,
        library: str,
        chunk_size: int = 1 << 20,
        compression: Compression = "lz4",
        count_sequences: bool = False,
        data_crc: bool = False,
        name: str | None = None,
    ) -> None:
        """Write to ``fileobj`` (from its current position) once :meth:`start` is called."""
        self._name = name if name is not None else str(getattr(fileobj, "name", "MCAP stream"))
        if compression not in ("lz4", "none"):
            self._fail(f"unknown chunk compression {compression!r} (lz4 or none)")
        if chunk_size < 0:
            self._fail(f"chunk size {chunk_size} is negative")
        self._file = fileobj
        self._profile = profile
        self._library = library
        self._chunk_size = chunk_size
        self._compression = "lz4" if compression == "lz4" else ""
        self._count_sequences = count_sequences
        self._data_crc: int | None = 0 if data_crc else None
        self._pos = 0
        self._state = "new"  # new, open, finished
        self._schemas: list[bytes] = []
        self._channels: list[bytes] = []
        self._topics: dict[int, str] = {}
        self._next_sequence: dict[int, int] = {}
        self._metadata_indexes: list[tuple[int, int, str]] = []
        self._chunk_indexes: list[_ChunkIndex] = []
        self._counts: dict[int, int] = {}
        self._message_count = 0
        self._start_time = 0
        self._end_time = 0
        # the buffer: sealed batches, single messages not yet sealed, schema/channel records
        self._batches: list[_Batch] = []
        self._buffered = 0  # messages in _batches
        self._single_channel: list[int] = []
        self._single_log: list[int] = []
        self._single_publish: list[int] = []
        self._single_sequence: list[int] = []
        self._single_data: list[bytes] = []
        self._extras: list[_Extra] = []
        self._buffered_bytes = 0  # record bytes buffered (messages and extras)

    # -- life cycle ---------------------------------------------------------------------

    def __enter__(self) -> Self:
        """Start the file (:meth:`start`)."""
        self.start()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        """Finish the file unless an exception is in flight (the file object stays open)."""
        if exc_type is None:
            self.finish()

    def start(self) -> None:
        """Write the magic and the header record."""
        if self._state != "new":
            self._fail("the writer was already started")
        try:
            self._pos = self._file.tell()
        except (OSError, AttributeError, ValueError):
            self._pos = 0
        self._state = "open"
        self._write(MAGIC + _record(_HEADER, _string(self._profile) + _string(self._library)))

    def finish(self) -> None:
        """Write the buffered messages, the data end, the summary and the footer."""
        self._require_open()
        self._write_chunks(final=True)
        self._write(_record(_DATA_END, struct.pack("<I", self._data_crc or 0)))
        self._data_crc = None
        summary_start = self._pos
        summary = bytearray()
        offsets: list[tuple[int, int, int]] = []

        def group(opcode: int, records: Sequence[bytes]) -> None:
            start = len(summary)
            summary.extend(b"".join(records))
            offsets.append((opcode, summary_start + start, len(summary) - start))

        group(_SCHEMA, self._schemas)
        group(_CHANNEL, self._channels)
        group(_STATISTICS, [self._statistics()])
        group(_CHUNK_INDEX, [self._chunk_index(c) for c in self._chunk_indexes])
        group(_ATTACHMENT_INDEX, [])
        group(
            _METADATA_INDEX,
            [
                _record(_METADATA_INDEX, struct.pack("<QQ", offset, length) + _string(name))
                for offset, length, name in self._metadata_indexes
            ],
        )
        offset_start = summary_start + len(summary)
        for opcode, start, length in offsets:
            summary.extend(_record(_SUMMARY_OFFSET, struct.pack("<BQQ", opcode, start, length)))
        footer_start = struct.pack("<BQQQ", _FOOTER, 20, summary_start, offset_start)
        crc = zlib.crc32(footer_start, zlib.crc32(summary))
        self._write(bytes(summary) + footer_start + struct.pack("<I", crc) + MAGIC)
        self._state = "finished"

    # -- registration -------------------------------------------------------------------

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        """Register a schema; returns its id (1, 2, ...)."""
        self._require_open()
        schema_id = len(self._schemas) + 1
        if schema_id > _MAX_ID:
            self._fail(f"too many schemas (at most {_MAX_ID})")
        body = (
            struct.pack("<H", schema_id)
            + _string(name)
            + _string(encoding)
            + struct.pack("<I", len(data))
            + bytes(data)
        )
        record = _record(_SCHEMA, body)
        self._schemas.append(record)
        self._add_extra(_Extra(self._pending_count(), record, 0))
        return schema_id

    def register_channel(
        self, topic: str, message_encoding: str, schema_id: int, metadata: Mapping[str, str]
    ) -> int:
        """Register a channel (``schema_id`` 0: no schema); returns its id (1, 2, ...)."""
        self._require_open()
        if not 0 <= schema_id <= len(self._schemas):
            self._fail(f"channel {topic}: schema {schema_id} is not registered")
        channel_id = len(self._channels) + 1
        if channel_id > _MAX_ID:
            self._fail(f"too many channels (at most {_MAX_ID})")
        body = (
            struct.pack("<HH", channel_id, schema_id)
            + _string(topic)
            + _string(message_encoding)
            + _str_map(metadata)
        )
        record = _record(_CHANNEL, body)
        self._channels.append(record)
        self._topics[channel_id] = topic
        self._next_sequence[channel_id] = 0
        self._add_extra(_Extra(self._pending_count(), record, channel_id))
        return channel_id

    # -- messages -----------------------------------------------------------------------

    def add_message(
        self,
        channel_id: int,
        log_time: int,
        data: bytes,
        publish_time: int | None = None,
        sequence: int | None = None,
    ) -> None:
        """Buffer one message; the full chunks are written once the buffer is full."""
        self._require_open()
        if channel_id not in self._topics:
            self._fail(f"channel {channel_id} is not registered")
        publish = log_time if publish_time is None else publish_time
        for what, value in (("log time", log_time), ("publish time", publish)):
            if not 0 <= value <= _MAX_TIME:
                self._fail(f"{self._topic(channel_id)}: {what} {value} ns is outside [0, 2^64)")
        if sequence is None:
            sequence = self._take_sequences(channel_id, 1)
        elif not 0 <= sequence <= _MAX_SEQUENCE:
            self._fail(f"{self._topic(channel_id)}: sequence {sequence} is outside [0, 2^32)")
        self._single_channel.append(channel_id)
        self._single_log.append(log_time)
        self._single_publish.append(publish)
        self._single_sequence.append(sequence)
        self._single_data.append(data)
        self._buffered_bytes += _HEAD + len(data)
        if self._buffered_bytes > self._chunk_size:
            self._write_chunks(final=False)

    def add_batch(
        self,
        channel_id: int,
        log_times: NDArray[np.int64] | NDArray[np.uint64],
        payload: NDArray[np.uint8],
        offsets: NDArray[np.int64],
        publish_times: NDArray[np.int64] | NDArray[np.uint64] | None = None,
        sequences: NDArray[np.integer] | None = None,
    ) -> None:
        """Buffer k messages of one channel: message i is ``payload[offsets[i]:offsets[i+1]]``.

        ``offsets`` has k + 1 nondecreasing entries within ``payload``; the arrays are
        copied only when needed (do not change them before the next :meth:`flush`).
        """
        self._require_open()
        if channel_id not in self._topics:
            self._fail(f"channel {channel_id} is not registered")
        if payload.dtype != np.uint8:
            self._fail(f"{self._topic(channel_id)}: the payload must be a uint8 array")
        data = np.ascontiguousarray(payload).reshape(-1)
        bounds = np.asarray(offsets)
        if bounds.ndim != 1 or bounds.dtype.kind not in "iu" or len(bounds) == 0:
            self._fail(f"{self._topic(channel_id)}: offsets must be a 1-d integer array of k + 1")
        bounds = bounds.astype(np.int64, copy=False)
        length = np.diff(bounds)
        if bounds[0] < 0 or bounds[-1] > len(data) or (length < 0).any():
            self._fail(
                f"{self._topic(channel_id)}: offsets must be nondecreasing within the payload "
                f"of {len(data)} bytes"
            )
        self._add_batch(channel_id, log_times, publish_times, sequences, data, bounds[:-1], length)

    def add_fixed(
        self,
        channel_id: int,
        log_times: NDArray[np.int64] | NDArray[np.uint64],
        rows: NDArray[np.uint8],
        publish_times: NDArray[np.int64] | NDArray[np.uint64] | None = None,
        sequences: NDArray[np.integer] | None = None,
    ) -> None:
        """Buffer k messages of one channel and one size: row i of ``rows`` (k, size)."""
        self._require_open()
        if channel_id not in self._topics:
            self._fail(f"channel {channel_id} is not registered")
        if rows.ndim != 2 or rows.dtype != np.uint8:
            self._fail(f"{self._topic(channel_id)}: rows must be a uint8 array (k, size)")
        k, size = rows.shape
        data = np.ascontiguousarray(rows).reshape(-1)
        start = np.arange(k, dtype=np.int64) * size
        length = np.full(k, size, dtype=np.int64)
        self._add_batch(channel_id, log_times, publish_times, sequences, data, start, length)

    def add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        """Write a metadata record now (before the buffered messages, as mcap's writer)."""
        self._require_open()
        record = _record(_METADATA, _string(name) + _str_map(data))
        self._metadata_indexes.append((self._pos, len(record), name))
        self._write(record)

    @property
    def start_time(self) -> int | None:
        """The smallest log time in the chunks written so far (``None``: no message yet)."""
        return self._start_time if self._message_count else None

    def flush(self) -> None:
        """Write every buffered message as chunks (then flush the file object)."""
        self._require_open()
        self._write_chunks(final=True)
        try:
            self._file.flush()
        except OSError as err:
            self._fail(f"cannot write: {err.strerror or err}", err)

    # -- internals ----------------------------------------------------------------------

    def _fail(self, reason: str, err: BaseException | None = None) -> None:
        raise OutputError(f"{self._name}: {reason}") from err

    def _topic(self, channel_id: int) -> str:
        return f"topic {self._topics[channel_id]}"

    def _require_open(self) -> None:
        if self._state != "open":
            what = "not started" if self._state == "new" else "finished"
            self._fail(f"the MCAP writer is {what}")

    def _write(self, data: bytes | bytearray | memoryview) -> None:
        try:
            self._file.write(data)
        except OSError as err:
            self._fail(f"cannot write: {err.strerror or err}", err)
        self._pos += len(data)
        if self._data_crc is not None:
            self._data_crc = zlib.crc32(data, self._data_crc)

    def _pending_count(self) -> int:
        return self._buffered + len(self._single_channel)

    def _add_extra(self, extra: _Extra) -> None:
        self._extras.append(extra)
        self._buffered_bytes += len(extra.record)

    def _take_sequences(self, channel_id: int, count: int) -> int:
        if not self._count_sequences:
            return 0
        first = self._next_sequence[channel_id]
        if first + count - 1 > _MAX_SEQUENCE:
            self._fail(f"{self._topic(channel_id)}: more than 2^32 messages to number")
        self._next_sequence[channel_id] = first + count
        return first

    def _times(
        self, channel_id: int, what: str, values: NDArray[np.int64] | NDArray[np.uint64], k: int
    ) -> U64:
        times = np.asarray(values)
        if times.shape != (k,) or times.dtype.kind not in "iu":
            self._fail(f"{self._topic(channel_id)}: {what} must be a 1-d integer array of {k}")
        if times.dtype.kind == "i" and k and int(times.min()) < 0:
            self._fail(f"{self._topic(channel_id)}: {what} {int(times.min())} ns is negative")
        return times.astype(np.uint64, copy=False)

    def _add_batch(
        self,
        channel_id: int,
        log_times: NDArray[np.int64] | NDArray[np.uint64],
        publish_times: NDArray[np.int64] | NDArray[np.uint64] | None,
        sequences: NDArray[np.integer] | None,
        payload: U8,
        start: I64,
        length: I64,
    ) -> None:
        k = len(length)
        log = self._times(channel_id, "log times", log_times, k)
        publish = (
            log
            if publish_times is None
            else self._times(channel_id, "publish times", publish_times, k)
        )
        if sequences is None:
            first = self._take_sequences(channel_id, k)
            if self._count_sequences:
                sequence = np.arange(first, first + k, dtype=np.uint32)
            else:
                sequence = np.zeros(k, dtype=np.uint32)
        else:
            seq = np.asarray(sequences)
            if seq.shape != (k,) or seq.dtype.kind not in "iu":
                self._fail(
                    f"{self._topic(channel_id)}: sequences must be a 1-d integer array of {k}"
                )
            if k and (int(seq.min()) < 0 or int(seq.max()) > _MAX_SEQUENCE):
                self._fail(f"{self._topic(channel_id)}: a sequence is outside [0, 2^32)")
            sequence = seq.astype(np.uint32)
        if k == 0:
            return
        self._seal_singles()
        channel = np.full(k, channel_id, dtype=np.uint16)
        self._batches.append(_Batch(channel, log, publish, sequence, payload, start, length))
        self._buffered += k
        self._buffered_bytes += _HEAD * k + int(length.sum())

    def _seal_singles(self) -> None:
        """Turn the single messages buffered into one batch (keeping the order of adds)."""
        k = len(self._single_channel)
        if k == 0:
            return
        length = np.fromiter((len(d) for d in self._single_data), dtype=np.int64, count=k)
        batch = _Batch(
            np.array(self._single_channel, dtype=np.uint16),
            np.array(self._single_log, dtype=np.uint64),
            np.array(self._single_publish, dtype=np.uint64),
            np.array(self._single_sequence, dtype=np.uint32),
            np.frombuffer(b"".join(self._single_data), dtype=np.uint8),
            _exclusive_cumsum(length),
            length,
        )
        self._batches.append(batch)
        self._buffered += k
        for values in (
            self._single_channel,
            self._single_log,
            self._single_publish,
            self._single_sequence,
            self._single_data,
        ):
            values.clear()

    def _write_chunks(self, final: bool) -> None:
        """Merge the buffer by log time and write its chunks (``final``: the last one too)."""
        self._seal_singles()
        if not self._batches:
            return
        batches, self._batches = self._batches, []
        merged = _merge(batches)
        k = merged.count
        # where each schema/channel record goes: before message ins[e] of the merged order
        extras, self._extras = self._extras, []
        first_of = dict[int, int]()
        if extras:
            ids, first = np.unique(merged.channel, return_index=True)
            first_of = dict(zip(ids.tolist(), first.tolist(), strict=True))
        ins = [
            min(e.position, first_of.get(e.channel_id, k)) if e.channel_id else e.position
            for e in extras
        ]
        for i in range(len(ins) - 2, -1, -1):  # keep registration order (schema first)
            ins[i] = min(ins[i], ins[i + 1])
        ins_arr = np.array(ins, dtype=np.int64)
        extra_size = np.array([len(e.record) for e in extras], dtype=np.int64)
        msg_size = merged.length + _HEAD
        sizes = np.insert(msg_size, ins_arr, extra_size) if extras else msg_size
        is_message = np.insert(np.ones(k, bool), ins_arr, False) if extras else None
        cum = np.cumsum(sizes)
        extra_pos = ins_arr + np.arange(len(extras), dtype=np.int64)
        message_pos = (
            np.flatnonzero(is_message) if is_message is not None else np.arange(k, dtype=np.int64)
        )
        n = len(sizes)

        def messages_before(s: int) -> int:
            return s - int(np.searchsorted(extra_pos, s, side="left"))

        s = 0
        while s < n:
            base = int(cum[s - 1]) if s else 0
            end = int(np.searchsorted(cum, base + self._chunk_size, side="right"))
            m = int(np.searchsorted(message_pos, s, side="left"))
            if m == k:  # only schema/channel records left: they wait for a message
                break
            end = max(end, int(message_pos[m]))
            if end >= n:
                if not final:
                    break
                end = n - 1
            lo, hi = messages_before(s), messages_before(end + 1)
            e0, e1 = np.searchsorted(extra_pos, [s, end + 1], side="left").tolist()
            chunk_extras = [(int(ins_arr[e]) - lo, extras[e].record) for e in range(e0, e1)]
            self._write_chunk(merged, lo, hi, chunk_extras)
            s = end + 1
        # what was not written stays buffered: the rest of the merge, then later adds
        lo = messages_before(s)
        self._extras = [
            _Extra(max(int(ins_arr[e]) - lo, 0), extras[e].record, extras[e].channel_id)
            for e in range(len(extras))
            if extra_pos[e] >= s
        ]
        self._buffered_bytes = int(extra_size[extra_pos >= s].sum()) if extras else 0
        if lo < k:
            rest = slice(lo, k)
            length = merged.length[rest]
            self._batches = [
                _Batch(
                    merged.channel[rest],
                    merged.log_time[rest],
                    merged.publish_time[rest],
                    merged.sequence[rest],
                    _gather(merged.payload, merged.start[rest], length),
                    _exclusive_cumsum(length),
                    length,
                )
            ]
            self._buffered_bytes += int(msg_size[rest].sum())
        self._buffered = k - lo

    def _write_chunk(
        self, merged: _Batch, lo: int, hi: int, extras: list[tuple[int, bytes]]
    ) -> None:
        """Write one chunk of the merged messages ``lo:hi`` (and records before message i)."""
        n = hi - lo
        length = merged.length[lo:hi]
        channel = merged.channel[lo:hi]
        log = merged.log_time[lo:hi]
        record_start = _exclusive_cumsum(length + _HEAD)
        # the chunk's records: the messages' bytes, with the extra records spliced in
        head = np.empty(n, dtype=_MESSAGE_HEAD)
        head["opcode"] = _MESSAGE
        head["length"] = length + (_HEAD - 9)
        head["channel_id"] = channel
        head["sequence"] = merged.sequence[lo:hi]
        head["log_time"] = log
        head["publish_time"] = merged.publish_time[lo:hi]
        body = np.empty(int(record_start[-1] + length[-1] + _HEAD), dtype=np.uint8)
        heads = head.view(np.uint8).reshape(n, _HEAD)
        if (length == length[0]).all():
            body.reshape(n, _HEAD + int(length[0]))[:, :_HEAD] = heads
        else:
            sliding_window_view(body, _HEAD, writeable=True)[record_start] = heads
        _copy_into(body, record_start + _HEAD, merged.payload, merged.start[lo:hi], length)
        offsets = record_start
        if extras:
            at = np.array([i for i, _ in extras], dtype=np.int64)
            cut = np.append(record_start, len(body))[at]
            pieces: list[bytes] = []
            prev = 0
            for (_, record), c in zip(extras, cut.tolist(), strict=True):
                pieces += [body[prev:c].tobytes(), record]
                prev = c
            pieces.append(body[prev:].tobytes())
            data: bytes | memoryview = b"".join(pieces)
            shift = np.cumsum([0] + [len(r) for _, r in extras])
            offsets = record_start + shift[np.searchsorted(at, np.arange(n), side="right")]
        else:
            data = body.data
        compressed = lz4.frame.compress(data) if self._compression else data
        start_time, end_time = int(log.min()), int(log.max())
        chunk_head = (
            struct.pack("<QQQI", start_time, end_time, len(data), zlib.crc32(data))
            + _string(self._compression)
            + struct.pack("<Q", len(compressed))
        )
        chunk_offset = self._pos
        chunk_length = 9 + len(chunk_head) + len(compressed)
        self._write(struct.pack("<BQ", _CHUNK, chunk_length - 9) + chunk_head)
        self._write(compressed)
        # message indexes: per channel in order of first appearance, (log time, offset)
        ids, first, group = np.unique(channel, return_index=True, return_inverse=True)
        appearance = np.argsort(first, kind="stable")
        rank = np.empty(len(ids), dtype=np.int64)
        rank[appearance] = np.arange(len(ids))
        order = np.argsort(rank[group], kind="stable") if len(ids) > 1 else slice(None)
        pairs = np.empty((n, 2), dtype="<u8")
        pairs[:, 0] = log[order]
        pairs[:, 1] = offsets[order]
        counts = np.bincount(rank[group], minlength=len(ids))
        bounds = np.concatenate([[0], np.cumsum(counts)]).tolist()
        index_offsets: list[tuple[int, int]] = []
        index_start = self._pos
        records: list[bytes] = []
        for r, channel_id in enumerate(ids[appearance].tolist()):
            index_offsets.append((channel_id, self._pos + sum(map(len, records))))
            count = bounds[r + 1] - bounds[r]
            records.append(
                struct.pack("<BQHI", _MESSAGE_INDEX, 6 + 16 * count, channel_id, 16 * count)
                + pairs[bounds[r] : bounds[r + 1]].tobytes()
            )
            self._counts[channel_id] = self._counts.get(channel_id, 0) + count
        self._write(b"".join(records))
        self._chunk_indexes.append(
            _ChunkIndex(
                start_time,
                end_time,
                chunk_offset,
                chunk_length,
                tuple(index_offsets),
                self._pos - index_start,
                self._compression,
                len(compressed),
                len(data),
            )
        )
        if self._message_count == 0:
            self._start_time, self._end_time = start_time, end_time
        else:
            self._start_time = min(self._start_time, start_time)
            self._end_time = max(self._end_time, end_time)
        self._message_count += n

    def _chunk_index(self, c: _ChunkIndex) -> bytes:
        offsets = b"".join(struct.pack("<HQ", cid, off) for cid, off in c.index_offsets)
        body = (
            struct.pack("<QQQQI", c.start_time, c.end_time, c.offset, c.length, len(offsets))
            + offsets
            + struct.pack("<Q", c.index_length)
            + _string(c.compression)
            + struct.pack("<QQ", c.compressed_size, c.uncompressed_size)
        )
        return _record(_CHUNK_INDEX, body)

    def _statistics(self) -> bytes:
        counts = b"".join(struct.pack("<HQ", cid, n) for cid, n in self._counts.items())
        body = struct.pack(
            "<QHIIIIQQI",
            self._message_count,
            len(self._schemas),
            len(self._channels),
            0,
            len(self._metadata_indexes),
            len(self._chunk_indexes),
            self._start_time,
            self._end_time,
            len(counts),
        )
        return _record(_STATISTICS, body + counts)


def _merge(batches: list[_Batch]) -> _Batch:
    """The batches' messages in one batch, sorted by log time (stable: ties in add order)."""
    if len(batches) == 1:
        merged = batches[0]
    else:
        base = np.cumsum([0, *(len(b.payload) for b in batches[:-1])])
        merged = _Batch(
            np.concatenate([b.channel for b in batches]),
            np.concatenate([b.log_time for b in batches]),
            np.concatenate([b.publish_time for b in batches]),
            np.concatenate([b.sequence for b in batches]),
            np.concatenate([b.payload for b in batches]),
            np.concatenate([b.start + base[i] for i, b in enumerate(batches)]),
            np.concatenate([b.length for b in batches]),
        )
    log = merged.log_time
    if len(log) < 2 or bool((log[1:] >= log[:-1]).all()):
        return merged
    order = np.argsort(log, kind="stable")
    return _Batch(
        merged.channel[order],
        log[order],
        merged.publish_time[order],
        merged.sequence[order],
        merged.payload,
        merged.start[order],
        merged.length[order],
    )
