"""FastMcapWriter: read back by mcap, rosbags and our scanner; the bytes of mcap's Writer."""

from __future__ import annotations

import io
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any, cast

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from mcap.records import Chunk, ChunkIndex, MessageIndex
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.writer import CompressionType, IndexType, Writer
from rosbags.highlevel import AnyReader

from lislam_cli.errors import OutputError
from lislam_cli.logs import mcap_writer as mcapfast
from lislam_cli.logs import recovery
from lislam_cli.logs.mcap_writer import FastMcapWriter
from lislam_cli.logs.write import McapLogWriter
from lislam_cli.msgs import typestore

#: (topic, log time, publish time, sequence, bytes)
Msg = tuple[str, int, int, int, bytes]
TOPICS = ["/a", "/b", "/c", "/d"]


@dataclass(frozen=True)
class Add:
    """One call: ``kind`` single / batch / fixed, messages (topic index, log time, bytes)."""

    kind: str
    topic: int
    items: tuple[tuple[int, bytes], ...]


def schema_of(i: int) -> tuple[str, str, bytes]:
    return f"test_msgs/msg/Blob{i}", "ros2msg", b"uint8[] data"


def mcap_writer(out: io.BytesIO, chunk_size: int, compression: str = "lz4") -> Any:
    kind = CompressionType.LZ4 if compression == "lz4" else CompressionType.NONE
    return Writer(out, chunk_size=chunk_size, compression=kind, index_types=IndexType.ALL)


def fast_writer(out: io.BytesIO, chunk_size: int, **kwargs: Any) -> FastMcapWriter:
    return FastMcapWriter(out, profile="ros2", library="test", chunk_size=chunk_size, **kwargs)


def register_all(writer: Any) -> list[int]:
    ids = []
    for i, topic in enumerate(TOPICS):
        sid = writer.register_schema(*schema_of(i))
        ids.append(writer.register_channel(topic, "cdr", sid, {"k": topic}))
    return ids


def apply(writer: FastMcapWriter, ids: list[int], add: Add) -> None:
    cid = ids[add.topic]
    times = np.array([t for t, _ in add.items], dtype=np.int64)
    if add.kind == "single":
        for t, data in add.items:
            writer.add_message(cid, t, data)
    elif add.kind == "fixed" and len({len(d) for _, d in add.items}) <= 1:
        size = len(add.items[0][1]) if add.items else 0
        rows = np.frombuffer(b"".join(d for _, d in add.items), dtype=np.uint8)
        writer.add_fixed(cid, times, rows.reshape(len(add.items), size))
    else:
        payload = np.frombuffer(b"".join(d for _, d in add.items), dtype=np.uint8)
        offsets = np.cumsum([0] + [len(d) for _, d in add.items]).astype(np.int64)
        writer.add_batch(cid, times, payload, offsets)


def read_mcap(data: bytes, **kwargs: Any) -> list[Msg]:
    reader = make_reader(io.BytesIO(data), validate_crcs=True)
    return [
        (ch.topic, m.log_time, m.publish_time, m.sequence, bytes(m.data))
        for _, ch, m in reader.iter_messages(**kwargs)
    ]


def read_scan(data: bytes, tmp_path: Path) -> list[Msg]:
    """Messages in file order by our strict linear parser (sequence numbers not kept)."""
    path = tmp_path / "scan.mcap"
    path.write_bytes(data)
    found = recovery.scan(path)
    assert found.damage is None
    assert found.data_end
    assert found.footer
    assert found.summary
    topics = {cid: ch.topic for cid, ch in found.channels.items()}
    with path.open("rb") as file:
        scanner = recovery._Scanner(path, file)
        return [(topics[m.channel_id], m.log_time, m.log_time, 0, m.data) for m in scanner.run()]


def check_indexes(data: bytes) -> None:
    """Every message index points at its messages; chunk indexes at their chunks."""
    stream = StreamReader(io.BytesIO(data), emit_chunks=True, validate_crcs=True)
    records: list[Any] = list(stream.records)
    chunks: list[Chunk] = []
    indexes: dict[int, list[MessageIndex]] = {}
    for record in records:
        if isinstance(record, Chunk):
            chunks.append(record)
            indexes[len(chunks) - 1] = []
        elif isinstance(record, MessageIndex):
            indexes[len(chunks) - 1].append(record)
    chunk_indexes = [r for r in records if isinstance(r, ChunkIndex)]
    assert len(chunk_indexes) == len(chunks)
    for k, (chunk, cindex) in enumerate(zip(chunks, chunk_indexes, strict=True)):
        raw = data[cindex.chunk_start_offset : cindex.chunk_start_offset + cindex.chunk_length]
        assert raw[0] == 0x06
        assert cindex.message_start_time == chunk.message_start_time
        assert cindex.message_end_time == chunk.message_end_time
        assert cindex.compressed_size == len(chunk.data)
        assert cindex.uncompressed_size == chunk.uncompressed_size
        inner: list[Any] = breakup_chunk(chunk, validate_crc=True)
        messages = [r for r in inner if hasattr(r, "sequence")]
        times = [m.log_time for m in messages]
        assert chunk.message_start_time == min(times)
        assert chunk.message_end_time == max(times)
        assert sorted(cindex.message_index_offsets) == sorted(i.channel_id for i in indexes[k])
        total = 0
        for index in indexes[k]:
            offset = cindex.message_index_offsets[index.channel_id]
            assert data[offset] == 0x07
            mine = [m for m in messages if m.channel_id == index.channel_id]
            assert [t for t, _ in index.records] == [m.log_time for m in mine]
            total += len(index.records)
        assert total == len(messages)


def merged(segments: list[list[Add]]) -> list[tuple[str, int, bytes]]:
    """The expected file order: each flushed segment stable-sorted by log time."""
    out: list[tuple[str, int, bytes]] = []
    for segment in segments:
        items = [(TOPICS[a.topic], t, d) for a in segment for t, d in a.items]
        out += sorted(items, key=lambda m: m[1])
    return out


def write_fast(
    segments: list[list[Add]], chunk_size: int, lazy: bool = False, **kwargs: Any
) -> bytes:
    """``lazy``: register each channel just before its first message (else all first)."""
    out = io.BytesIO()
    with fast_writer(out, chunk_size, **kwargs) as writer:
        ids = [] if lazy else register_all(writer)
        known: dict[int, int] = {}
        for segment in segments:
            for add in segment:
                if lazy and add.topic not in known:
                    sid = writer.register_schema(*schema_of(add.topic))
                    known[add.topic] = writer.register_channel(
                        TOPICS[add.topic], "cdr", sid, {"k": TOPICS[add.topic]}
                    )
                apply(writer, ids or [known.get(i, 0) for i in range(len(TOPICS))], add)
            writer.flush()
        writer.add_metadata("run", {"seed": "1", "note": "é"})
    return out.getvalue()


def write_reference(messages: list[Msg], chunk_size: int) -> bytes:
    """The same messages with mcap's Writer, in the given order."""
    out = io.BytesIO()
    writer = mcap_writer(out, chunk_size)
    writer.start(profile="ros2", library="test")
    ids = dict(zip(TOPICS, register_all(writer), strict=True))
    for topic, log, publish, sequence, data in messages:
        writer.add_message(ids[topic], log_time=log, data=data, publish_time=publish,
                           sequence=sequence)  # fmt: skip
    writer.add_metadata("run", {"seed": "1", "note": "é"})
    writer.finish()
    return out.getvalue()


sizes = st.one_of(st.integers(0, 40), st.integers(0, 5000))
blobs = sizes.flatmap(lambda n: st.binary(min_size=n, max_size=n))
adds = st.builds(
    Add,
    st.sampled_from(["single", "batch", "fixed"]),
    st.integers(0, len(TOPICS) - 1),
    st.lists(st.tuples(st.integers(0, 30), blobs), max_size=12).map(tuple),
)
segments_st = st.lists(st.lists(adds, max_size=5), min_size=1, max_size=4)
chunk_sizes = st.sampled_from([0, 1, 100, 2000, 20_000, 1 << 20])


@pytest.mark.slow
@settings(max_examples=200)
@given(
    segments=segments_st,
    chunk_size=chunk_sizes,
    compression=st.sampled_from(["lz4", "none"]),
    lazy=st.booleans(),
)
def test_read_back_like_mcap_writer(
    segments: list[list[Add]],
    chunk_size: int,
    compression: str,
    lazy: bool,
    tmp_path_factory: Any,
) -> None:
    data = write_fast(segments, chunk_size, lazy, compression=compression)
    tmp = tmp_path_factory.mktemp("prop")
    file_order = read_mcap(data, log_time_order=False)
    # every message once, with its bytes, publish time = log time, sequence 0
    expected = merged(segments)
    key: Callable[[Any], Any] = lambda m: (m[1], m[0], m[-1])  # noqa: E731
    assert sorted(file_order, key=key) == sorted(
        [(tp, t, t, 0, d) for tp, t, d in expected], key=key
    )
    total = sum(31 + len(d) for _, _, d in expected) + 1000  # + the schemas and channels
    if total <= chunk_size or all(a.kind != "single" for s in segments for a in s):
        # nothing written before a flush: the file order is the merge of each segment
        assert [(tp, t, d) for tp, t, _, _, d in file_order] == expected
    assert read_scan(data, tmp) == file_order
    assert sorted(read_mcap(data), key=key) == sorted(file_order, key=key)
    times = [m[1] for m in read_mcap(data)]
    assert times == sorted(times)
    check_indexes(data)
    # mcap's Writer given the same messages: the same messages and summary read back
    reference = write_reference(file_order, chunk_size)
    assert read_mcap(reference) == read_mcap(data)
    for topic in {m[0] for m in file_order}:
        lo, hi = 5, 20
        want = [m for m in read_mcap(data) if m[0] == topic and lo <= m[1] < hi]
        assert read_mcap(data, topics=[topic], starting_at=lo, ending_before=hi) == want
    if lazy:  # channel ids in order of first use: the summaries cannot be compared
        return
    mine = make_reader(io.BytesIO(data)).get_summary()
    theirs = make_reader(io.BytesIO(reference)).get_summary()
    assert mine is not None
    assert theirs is not None
    assert mine.statistics is not None
    assert theirs.statistics is not None
    # the same, except the chunks: ours were also closed at each flush
    assert mine.statistics.chunk_count == len(mine.chunk_indexes)
    mine.statistics.chunk_count = theirs.statistics.chunk_count
    assert mine.statistics == theirs.statistics
    assert mine.schemas == theirs.schemas
    assert mine.channels == theirs.channels


in_order = st.lists(
    st.tuples(
        st.integers(0, len(TOPICS) - 1),
        st.integers(0, 3),  # time step (0: a tie)
        blobs,
        st.sampled_from(["message", "message", "message", "flush", "metadata"]),
    ),
    max_size=60,
)


@pytest.mark.slow
@settings(max_examples=200)
@given(calls=in_order, chunk_size=chunk_sizes, compression=st.sampled_from(["lz4", "none"]))
def test_same_bytes_as_mcap_writer(
    calls: list[tuple[int, int, bytes, str]], chunk_size: int, compression: str
) -> None:
    """In log-time order, registering channels on first use: the bytes of mcap's Writer."""
    theirs_out, mine_out = io.BytesIO(), io.BytesIO()
    theirs = mcap_writer(theirs_out, chunk_size, compression)
    theirs.start(profile="ros2", library="test")
    mine = fast_writer(mine_out, chunk_size, compression=compression)
    mine.start()
    ids: dict[int, int] = {}
    t = 0
    for topic, step, data, what in calls:
        t += step
        if topic not in ids:
            ids[topic] = theirs.register_channel(
                TOPICS[topic], "cdr", theirs.register_schema(*schema_of(topic)), {"k": "v"}
            )
            assert ids[topic] == mine.register_channel(
                TOPICS[topic], "cdr", mine.register_schema(*schema_of(topic)), {"k": "v"}
            )
        theirs.add_message(ids[topic], log_time=t, data=data, publish_time=t + 1, sequence=step)
        mine.add_message(ids[topic], t, data, publish_time=t + 1, sequence=step)
        if what == "flush":
            theirs.flush()
            mine.flush()
        elif what == "metadata":
            theirs.add_metadata(f"m{t}", {"t": str(t)})
            mine.add_metadata(f"m{t}", {"t": str(t)})
    theirs.finish()
    mine.finish()
    assert mine_out.getvalue() == theirs_out.getvalue()


def blob_batches(n: int, seed: int) -> list[tuple[int, np.ndarray, np.ndarray]]:
    rng = np.random.default_rng(seed)
    out = []
    for c in range(len(TOPICS)):
        times = np.sort(rng.integers(0, 10_000, size=n)).astype(np.int64)
        rows = rng.integers(0, 4, size=(n, 50 + 10 * c), dtype=np.uint8)
        out.append((c, times, rows))
    return out


def write_batches(seed: int, **kwargs: Any) -> bytes:
    out = io.BytesIO()
    with fast_writer(out, 4096, **kwargs) as writer:
        ids = register_all(writer)
        for c, times, rows in blob_batches(300, seed):
            writer.add_fixed(ids[c], times, rows)
        writer.add_metadata("run", {"a": "b"})
    return out.getvalue()


@pytest.mark.parametrize("distinct", [1, 3, 100])
def test_copies_of_many_sizes(distinct: int) -> None:
    """The scattered copy of message bytes: per size, or by index arrays for many sizes."""
    rng = np.random.default_rng(distinct)
    length = rng.integers(0, 40, size=300) % distinct
    start = rng.integers(0, 1000, size=300)
    payload = rng.integers(0, 256, size=1100, dtype=np.uint8)
    got = mcapfast._gather(payload, start.astype(np.int64), length.astype(np.int64))
    want = b"".join(payload[a : a + n].tobytes() for a, n in zip(start, length, strict=True))
    assert got.tobytes() == want


def test_deterministic() -> None:
    assert write_batches(1) == write_batches(1)
    assert write_batches(1) != write_batches(2)


def test_batches_merged_by_log_time(tmp_path: Path) -> None:
    data = write_batches(3)
    expected = sorted(
        ((TOPICS[c], int(t), bytes(r)) for c, times, rows in blob_batches(300, 3)
         for t, r in zip(times, rows, strict=True)),
        key=lambda m: m[1],
    )  # fmt: skip
    assert [(tp, t, d) for tp, t, _, _, d in read_mcap(data, log_time_order=False)] == expected
    assert [(tp, t, d) for tp, t, _, _, d in read_scan(data, tmp_path)] == expected
    check_indexes(data)
    summary = make_reader(io.BytesIO(data)).get_summary()
    assert summary is not None
    stats = summary.statistics
    assert stats is not None
    assert stats.message_count == 1200
    assert stats.channel_message_counts == {1: 300, 2: 300, 3: 300, 4: 300}
    assert stats.message_start_time == expected[0][1]
    assert stats.message_end_time == expected[-1][1]
    assert (stats.schema_count, stats.channel_count, stats.metadata_count) == (4, 4, 1)
    assert stats.chunk_count == len(summary.chunk_indexes) > 10
    reader = make_reader(io.BytesIO(data))
    assert [(m.name, m.metadata) for m in reader.iter_metadata()] == [("run", {"a": "b"})]


def test_rosbags_reads_it(tmp_path: Path) -> None:
    path = tmp_path / "out.mcap"
    path.write_bytes(write_batches(4))
    with AnyReader([path]) as reader:
        assert {t: i.msgtype for t, i in reader.topics.items()} == {
            topic: schema_of(i)[0] for i, topic in enumerate(TOPICS)
        }
        got = [(conn.topic, t, bytes(raw)) for conn, t, raw in reader.messages()]
    assert got == [(tp, t, d) for tp, t, _, _, d in read_mcap(path.read_bytes())]


@pytest.mark.parametrize("register", [False, True])
def test_empty_file(tmp_path: Path, register: bool) -> None:
    out = io.BytesIO()
    with fast_writer(out, 1024) as writer:
        if register:
            register_all(writer)
        writer.flush()
    data = out.getvalue()
    assert read_mcap(data) == []
    summary = make_reader(io.BytesIO(data)).get_summary()
    assert summary is not None
    assert summary.statistics is not None
    assert summary.statistics.message_count == 0
    assert summary.statistics.channel_count == (4 if register else 0)
    assert summary.chunk_indexes == []
    assert read_scan(data, tmp_path) == []
    path = tmp_path / "empty.mcap"
    path.write_bytes(data)
    with AnyReader([path]) as reader:
        assert list(reader.messages()) == []


def test_data_section_crc() -> None:
    data = write_batches(5, data_crc=True)
    records: list[Any] = list(StreamReader(io.BytesIO(data), validate_crcs=True).records)
    data_end = [r for r in records if type(r).__name__ == "DataEnd"]
    assert data_end[0].data_section_crc != 0
    assert write_batches(5) != data  # the default writes 0, like mcap's Writer
    broken = bytearray(data)
    broken[32] ^= 0x01  # the last letter of the header's library name ("test")
    with pytest.raises(Exception, match="crc"):
        list(StreamReader(io.BytesIO(bytes(broken)), validate_crcs=True).records)


def test_sequences_counted_per_channel() -> None:
    out = io.BytesIO()
    with fast_writer(out, 200, count_sequences=True) as writer:
        a, b, *_ = register_all(writer)
        writer.add_message(a, 5, b"x")
        writer.add_fixed(b, np.array([1, 2, 3]), np.zeros((3, 4), dtype=np.uint8))
        writer.add_batch(a, np.array([6, 7]), np.zeros(3, dtype=np.uint8), np.array([0, 1, 3]))
        writer.add_message(b, 9, b"y")
        writer.add_message(a, 8, b"z", sequence=77)
    seqs = [(tp, t, s) for tp, t, _, s, _ in read_mcap(out.getvalue())]
    assert seqs == [
        ("/b", 1, 0), ("/b", 2, 1), ("/b", 3, 2), ("/a", 5, 0), ("/a", 6, 1), ("/a", 7, 2),
        ("/a", 8, 77), ("/b", 9, 3),
    ]  # fmt: skip


def test_channel_registered_after_earlier_messages(tmp_path: Path) -> None:
    """A channel whose first message sorts before its registration is still declared first."""
    out = io.BytesIO()
    with fast_writer(out, 1 << 20) as writer:
        a = writer.register_channel("/a", "cdr", writer.register_schema(*schema_of(0)), {})
        writer.add_message(a, 10, b"late")
        b = writer.register_channel("/b", "cdr", writer.register_schema(*schema_of(1)), {})
        writer.add_message(b, 1, b"early")
    data = out.getvalue()
    assert [m[:2] for m in read_scan(data, tmp_path)] == [("/b", 1), ("/a", 10)]
    check_indexes(data)


def test_uint64_times_and_publish_times() -> None:
    out = io.BytesIO()
    top = 2**64 - 1
    with fast_writer(out, 100) as writer:
        a, *_ = register_all(writer)
        times = np.array([0, 2**63, top], dtype=np.uint64)
        writer.add_fixed(a, times, np.ones((3, 2), dtype=np.uint8), publish_times=times[::-1])
    got = [(t, p) for _, t, p, _, _ in read_mcap(out.getvalue())]
    assert got == [(0, top), (2**63, 2**63), (top, 0)]


def test_refusals() -> None:
    writer = fast_writer(io.BytesIO(), 100)
    with pytest.raises(OutputError, match="not started"):
        writer.register_schema("a", "b", b"")
    writer.start()
    with pytest.raises(OutputError, match="already started"):
        writer.start()
    (a, *_) = register_all(writer)
    with pytest.raises(OutputError, match="not registered"):
        writer.add_message(99, 0, b"")
    with pytest.raises(OutputError, match="schema 9 is not registered"):
        writer.register_channel("/x", "cdr", 9, {})
    with pytest.raises(OutputError, match="outside"):
        writer.add_message(a, -1, b"")
    with pytest.raises(OutputError, match="negative"):
        writer.add_fixed(a, np.array([-5]), np.zeros((1, 1), dtype=np.uint8))
    with pytest.raises(OutputError, match="1-d integer array of 2"):
        writer.add_fixed(a, np.array([1]), np.zeros((2, 1), dtype=np.uint8))
    with pytest.raises(OutputError, match="nondecreasing"):
        writer.add_batch(a, np.array([1, 2]), np.zeros(4, dtype=np.uint8), np.array([0, 3, 2]))
    with pytest.raises(OutputError, match="nondecreasing"):
        writer.add_batch(a, np.array([1]), np.zeros(4, dtype=np.uint8), np.array([0, 5]))
    with pytest.raises(OutputError, match="uint8"):
        writer.add_batch(a, np.array([1]), np.zeros(1, dtype=np.int32), np.array([0, 1]))
    with pytest.raises(OutputError, match="compression"):
        FastMcapWriter(io.BytesIO(), profile="", library="", compression="zstd")  # type: ignore[arg-type]
    writer.finish()
    with pytest.raises(OutputError, match="finished"):
        writer.add_message(a, 0, b"")


class _Full(io.RawIOBase):
    name = "full.mcap"

    def writable(self) -> bool:
        return True

    def write(self, data: Any) -> int:
        raise OSError(28, "No space left on device")


def test_write_failure_is_an_output_error() -> None:
    with pytest.raises(OutputError, match=r"full\.mcap: cannot write: No space left"):
        FastMcapWriter(cast(IO[bytes], _Full()), profile="", library="").start()


# -- McapLogWriter: the batch interface -------------------------------------------------


def test_log_writer_batches_and_singles_merge(tmp_path: Path) -> None:
    path = tmp_path / "out.mcap"
    pose = bytes(range(60))
    with McapLogWriter(path) as out:
        out.write_raw("/single", typestore.POSE_STAMPED, pose, 15)
        out.write_fixed_raw(
            "/fixed", typestore.POSE_STAMPED, np.array([10, 20, 30]), np.ones((3, 8), np.uint8)
        )
        out.write_many_raw(
            "/many",
            typestore.VECTOR3_STAMPED,
            np.array([5, 25], dtype=np.int64),
            np.arange(7, dtype=np.uint8),
            np.array([0, 3, 7], dtype=np.int64),
        )
        out.flush()
        out.write_fixed_raw(
            "/fixed", typestore.POSE_STAMPED, np.array([1]), np.zeros((1, 8), np.uint8)
        )
        with pytest.raises(OutputError, match="has type"):
            out.write_fixed_raw("/fixed", typestore.IMU, np.array([1]), np.zeros((1, 8), np.uint8))
        with pytest.raises(
            OutputError, match=r"out\.mcap: topic /fixed: log times -1 ns is negative"
        ):
            out.write_fixed_raw(
                "/fixed", typestore.POSE_STAMPED, np.array([-1]), np.zeros((1, 8), np.uint8)
            )
        out.add_metadata("m", {"a": "b"})
    got = [(tp, t) for tp, t, _, _, _ in read_mcap(path.read_bytes(), log_time_order=False)]
    assert got == [
        ("/many", 5), ("/fixed", 10), ("/single", 15), ("/fixed", 20), ("/many", 25),
        ("/fixed", 30), ("/fixed", 1),
    ]  # fmt: skip
    messages = read_mcap(path.read_bytes(), log_time_order=False)
    assert messages[0][-1] == bytes(range(3))
    assert messages[4][-1] == bytes([3, 4, 5, 6])
    assert messages[2][-1] == pose
    with AnyReader([path]) as reader:
        assert reader.topics["/many"].msgtype == typestore.VECTOR3_STAMPED
        assert len(list(reader.messages())) == 7


@pytest.mark.slow  # test-time budget (issue 14): CI runs it (python -m pytest -m slow)
def test_log_writer_bounded_buffer(tmp_path: Path) -> None:
    """Single messages go out in chunks as they come (not all kept until the end)."""
    path = tmp_path / "out.mcap"
    rng = np.random.default_rng(0)
    with McapLogWriter(path) as out:
        for k in range(30_000):
            out.write_raw("/x", typestore.POSE_STAMPED, rng.bytes(100), k)
        tmp = next(tmp_path.glob(".out.mcap.tmp-*"))
        assert tmp.stat().st_size > 2_500_000  # 3 full chunks of the 3.9 MB: written as it went
    assert len(read_mcap(path.read_bytes())) == 30_000


@pytest.mark.parametrize("spans", [3, 64, 500])
@pytest.mark.parametrize("sizes", [1, 40, 400])  # one size; many; more than the size groups
def test_span_copy_is_the_bytewise_copy(spans: int, sizes: int) -> None:
    rng = np.random.default_rng(spans * 1000 + sizes)
    payload = rng.integers(0, 256, 20_000, dtype=np.uint8)
    length = rng.integers(0, sizes, spans, dtype=np.int64) + (1 if sizes == 1 else 0)
    start = rng.integers(0, len(payload) - length.max(), spans, dtype=np.int64)
    dst = np.concatenate([[0], np.cumsum(length)[:-1]]).astype(np.int64)
    out = np.zeros(int(length.sum()), dtype=np.uint8)
    mcapfast._copy_into(out, dst, payload, start, length)
    expected = b"".join(payload[s : s + n].tobytes() for s, n in zip(start, length, strict=True))
    assert out.tobytes() == expected
    if spans >= mcapfast._COMPILED_COPY_FROM:  # the compiled copy checks its bounds
        with pytest.raises(IndexError):
            mcapfast._copy_into(out, dst + 1, payload, start, length)
