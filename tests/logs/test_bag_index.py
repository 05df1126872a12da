"""Chunk-wise ROS 1 bag reading: rosbags' messages in rosbags' order, or a refusal; and
``lislam run`` through it writes the bytes of the message-by-message reader."""

from __future__ import annotations

import hashlib
import struct
from pathlib import Path

import numpy as np
import pytest
from rosbags.interfaces import ConnectionExtRosbag1
from rosbags.rosbag1 import Reader, Writer

from lislam_cli.config.runconfig import RunConfig
from lislam_cli.logs import bag_index
from lislam_cli.logs.bag_index import _scan_py, open_chunked_bag, scan_records
from lislam_cli.msgs import typestore as schemas
from lislam_cli.run import pipeline
from lislam_cli.run.pipeline import run_log
from lislam_cli.sim.scenarios import Figure8Scenario, simulate
from lislam_cli.sim.write import write_simulation

COMPRESSIONS = {
    "none": None,
    "bz2": Writer.CompressionFormat.BZ2,
    "lz4": Writer.CompressionFormat.LZ4,
}


def _write(path: Path, times: list[tuple[int, int]], compression: str, threshold: int) -> None:
    """A bag of Vector3Stamped-typed raw payloads on three topics: ``(topic, time)``."""
    store = schemas.ros1_typestore()
    writer = Writer(path)
    fmt = COMPRESSIONS[compression]
    if fmt is not None:
        writer.set_compression(fmt)
    writer.chunk_threshold = threshold
    with writer:
        conns = [
            writer.add_connection(f"/t{k}", "std_msgs/msg/String", typestore=store)
            for k in range(3)
        ]
        for n, (k, t) in enumerate(times):
            data = struct.pack("<I", 8) + f"msg{n:05d}".encode()
            writer.write(conns[k], t, data)


def _chunked(path: Path) -> list[tuple[int, int, bytes]]:
    bag = open_chunked_bag(path)
    assert bag is not None
    out = []
    try:
        for chunk, _ in bag.chunks():
            for i in range(len(chunk)):
                data = chunk.buffer[chunk.start[i] : chunk.start[i] + chunk.size[i]].tobytes()
                out.append((int(chunk.channel[i]), int(chunk.log_time[i]), data))
    finally:
        bag.close()
    return out


def _rosbags(path: Path) -> list[tuple[int, int, bytes]]:
    with Reader(path) as reader:
        return [(c.id, t, bytes(d)) for c, t, d in reader.messages()]


@pytest.mark.parametrize("compression", sorted(COMPRESSIONS))
def test_chunks_give_rosbags_messages_in_rosbags_order(tmp_path: Path, compression: str) -> None:
    rng = np.random.default_rng(len(compression))
    times, t = [], 1_000_000_000
    for _ in range(600):
        t += int(rng.choice([0, 0, 1000, 5_000_000]))  # equal times across topics
        times.append((int(rng.integers(0, 3)), t))
    path = tmp_path / "a.bag"
    _write(path, times, compression, threshold=2000)
    got = _chunked(path)
    assert len(got) == 600
    assert got == _rosbags(path)


def test_compiled_scan_equals_the_python_scan(tmp_path: Path) -> None:
    path = tmp_path / "a.bag"
    _write(path, [(k % 3, 10 * k) for k in range(200)], "none", threshold=1 << 20)
    data = path.read_bytes()
    start = data.index(b"op=\x05")  # the one chunk record's header field
    with Reader(path) as reader:
        (info,) = reader.chunk_infos
        chunk = reader.chunks[info.pos]
    buf = np.frombuffer(data[chunk.datapos : chunk.datapos + chunk.datasize], np.uint8)
    assert start < chunk.datapos
    out = np.empty((len(buf) // 8 + 1, 5), dtype=np.int64)
    n = _scan_py(buf, out)
    rows = scan_records(buf)
    assert rows is not None
    assert n == len(rows) == 200
    np.testing.assert_array_equal(out[:n], rows)
    assert scan_records(buf[:-3]) is None  # cut short: the records do not add up


def test_unindexed_or_overlapping_bags_are_declined(tmp_path: Path) -> None:
    path = tmp_path / "a.bag"
    _write(path, [(k % 3, 10 * k) for k in range(300)], "none", threshold=1000)
    assert open_chunked_bag(path) is not None
    data = bytearray(path.read_bytes())
    at = data.index(b"index_pos=") + len(b"index_pos=")
    data[at : at + 8] = bytes(8)  # a killed recording: no index
    unindexed = tmp_path / "b.bag"
    unindexed.write_bytes(bytes(data))
    assert open_chunked_bag(unindexed) is None
    back = tmp_path / "c.bag"  # the second chunk's times go back into the first's
    _write(back, [(0, 10 * k) for k in range(100)] + [(1, 5)] * 100, "none", threshold=1000)
    assert open_chunked_bag(back) is None
    assert open_chunked_bag(tmp_path / "missing.bag") is None


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


# the lislam detections in the default run; the other types (the same chunk path, another
# decoder each) in the slow run (test-time budget, issue 14)
_SLOW = pytest.mark.slow


def _assert_chunked_run_is_the_message_run(
    bag: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """``bag`` runs through the chunk path (checked by a spy) to the bytes of the message
    path's run."""
    used: list[bool] = []
    real = bag_index.open_chunked_bag

    def spy(path: Path) -> bag_index.ChunkedBag | None:
        found = real(path)
        used.append(found is not None)
        return found

    monkeypatch.setattr(pipeline, "open_chunked_bag", spy)
    run_log(bag, tmp_path / "chunked.mcap", RunConfig())
    assert used
    assert all(used)
    monkeypatch.setattr(pipeline, "CHUNKED_READ", False)
    run_log(bag, tmp_path / "messages.mcap", RunConfig())
    assert _sha(tmp_path / "chunked.mcap") == _sha(tmp_path / "messages.mcap")


@pytest.mark.parametrize(
    "kind",
    ["lislam", *(pytest.param(k, marks=_SLOW) for k in ("fiducial", "apriltag", "vision"))],
)
def test_chunked_run_writes_the_bytes_of_the_message_run(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, kind: str
) -> None:
    bag = tmp_path / "f8.bag"
    # 12 s: more inputs than one block, so releases happen inside chunks too
    write_simulation(
        simulate(Figure8Scenario(duration=12.0, seed=3)), bag, fmt="ros1", detections=kind
    )
    _assert_chunked_run_is_the_message_run(bag, tmp_path, monkeypatch)


def _recompress(source: Path, target: Path, compression: str) -> None:
    """``source``'s connections and message bytes in a bag with compressed chunks."""
    writer = Writer(target)
    fmt = COMPRESSIONS[compression]
    assert fmt is not None
    writer.set_compression(fmt)
    writer.chunk_threshold = 64 * 1024  # many chunks: releases inside and across them
    with Reader(source) as reader, writer:
        conns = {}
        for c in reader.connections:
            ext = c.ext
            assert isinstance(ext, ConnectionExtRosbag1)
            conns[c.id] = writer.add_connection(
                c.topic,
                c.msgtype,
                msgdef=c.msgdef.data,
                md5sum=c.digest,
                callerid=ext.callerid,
                latching=ext.latching,
            )
        for c, t, data in reader.messages():
            writer.write(conns[c.id], t, data)


@pytest.mark.parametrize("compression", [pytest.param("bz2", marks=pytest.mark.slow), "lz4"])
def test_compressed_chunks_run_to_the_bytes_of_the_message_run(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, compression: str
) -> None:
    plain = tmp_path / "plain.bag"
    write_simulation(simulate(Figure8Scenario(duration=12.0, seed=3)), plain, fmt="ros1")
    bag = tmp_path / f"{compression}.bag"
    _recompress(plain, bag, compression)
    assert _rosbags(bag) == _rosbags(plain)
    assert f"compression={compression}".encode() in bag.read_bytes()
    _assert_chunked_run_is_the_message_run(bag, tmp_path, monkeypatch)
