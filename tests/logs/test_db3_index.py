"""Batch reading of ROS 2 sqlite3 bags: rosbags' messages in rosbags' order, or a refusal;
and ``lislam run`` through it writes the messages of the message-by-message reader."""

from __future__ import annotations

import sqlite3
from pathlib import Path

import pytest
from mcap.reader import make_reader
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode

from lislam_cli.config.runconfig import RunConfig
from lislam_cli.logs import db3_index
from lislam_cli.logs.db3_index import ChunkedDb3, open_chunked_db3
from lislam_cli.msgs import typestore as schemas
from lislam_cli.run import pipeline
from lislam_cli.run.pipeline import run_log
from lislam_cli.sim.scenarios import Figure8Scenario, simulate
from lislam_cli.sim.write import write_simulation

TOPICS = ("/t0", "/t1", "/t2")


def _write(
    path: Path,
    times: list[tuple[int, int]],
    storage: StoragePlugin = StoragePlugin.SQLITE3,
    compressed: bool = False,
) -> None:
    """A bag of raw payloads on three topics, written in the order of ``(topic, time)``."""
    writer = Writer(path, version=9, storage_plugin=storage)
    if compressed:
        writer.set_compression(CompressionMode.MESSAGE, CompressionFormat.ZSTD)
    with writer:
        store = schemas.typestore()
        conns = [writer.add_connection(t, "std_msgs/msg/String", typestore=store) for t in TOPICS]
        for k, (topic, time) in enumerate(times):
            writer.write(conns[topic], time, f"message {k}".encode())


def _expected(path: Path, topics: list[str]) -> list[tuple[str, int, bytes]]:
    with AnyReader([path], default_typestore=schemas.typestore()) as reader:
        wanted = [c for c in reader.connections if c.topic in topics]
        return [(c.topic, t, bytes(raw)) for c, t, raw in reader.messages(connections=wanted)]


def _got(bag: ChunkedDb3) -> list[tuple[str, int, bytes]]:
    out = []
    for chunk, _ in bag.chunks():
        for cid, t, start, size in zip(
            chunk.channel.tolist(),
            chunk.log_time.tolist(),
            chunk.start.tolist(),
            chunk.size.tolist(),
            strict=True,
        ):
            out.append((bag.channels[cid][0], t, chunk.buffer[start : start + size].tobytes()))
    return out


def test_batches_hold_rosbags_messages_in_rosbags_order(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(db3_index, "BATCH_ROWS", 7)  # many batches, ties across them
    # equal stamps on several topics, written out of time order
    times = [(k % 3, 10 * ((k * 7) % 50)) for k in range(200)] + [(1, 5)] * 10
    path = tmp_path / "bag"
    _write(path, times)
    for topics in (list(TOPICS), ["/t0", "/t2"], ["/t1"]):
        bag = open_chunked_db3(path, topics)
        assert bag is not None
        got = _got(bag)
        bag.close()
        assert got == _expected(path, topics)
        assert len(got) == sum(TOPICS[t] in topics for t, _ in times)


def test_other_bags_are_declined(tmp_path: Path) -> None:
    times = [(k % 3, 10 * k) for k in range(30)]
    _write(tmp_path / "mcap", times, StoragePlugin.MCAP)
    assert open_chunked_db3(tmp_path / "mcap", TOPICS) is None
    _write(tmp_path / "zstd", times, compressed=True)
    assert open_chunked_db3(tmp_path / "zstd", TOPICS) is None
    _write(tmp_path / "plain", times)
    assert open_chunked_db3(tmp_path / "plain", TOPICS) is not None
    (db,) = (tmp_path / "plain").glob("*.db3")
    with sqlite3.connect(db) as conn:  # rosbags' ORDER BY timestamp: ties in no set order
        conn.execute("DROP INDEX timestamp_idx")
    assert open_chunked_db3(tmp_path / "plain", TOPICS) is None
    assert open_chunked_db3(tmp_path / "missing", TOPICS) is None
    assert open_chunked_db3(db, TOPICS) is None  # a file, not the bag directory


def _messages(path: Path) -> list[tuple[str, int, bytes]]:
    with path.open("rb") as f:
        reader = make_reader(f)
        return [
            (c.topic, m.log_time, m.data) for _, c, m in reader.iter_messages(log_time_order=True)
        ]


# the lislam detections in the default run; the other types (the same batch path, another
# decoder each) in the slow run (test-time budget, issue 14), as in test_bag_index.py
@pytest.mark.parametrize(
    "kind",
    [
        "lislam",
        *(pytest.param(k, marks=pytest.mark.slow) for k in ("fiducial", "apriltag", "vision")),
    ],
)
def test_batch_run_writes_the_messages_of_the_message_run(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, kind: str
) -> None:
    bag = tmp_path / "f8"
    # 12 s: more inputs than one block, so blocks are released between batches
    write_simulation(
        simulate(Figure8Scenario(duration=12.0, seed=3)), bag, fmt="ros2-sqlite3", detections=kind
    )
    used: list[bool] = []
    real = db3_index.open_chunked_db3

    def spy(path: Path, topics: list[str]) -> ChunkedDb3 | None:
        found = real(path, topics)
        used.append(found is not None)
        return found

    monkeypatch.setattr(pipeline, "open_chunked_db3", spy)
    run_log(bag, tmp_path / "batched.mcap", RunConfig())
    assert used
    assert all(used)
    monkeypatch.setattr(pipeline, "CHUNKED_READ", False)
    run_log(bag, tmp_path / "messages.mcap", RunConfig())
    assert _messages(tmp_path / "batched.mcap") == _messages(tmp_path / "messages.mcap")
    # and the same metadata; the files' bytes differ only in where the output's chunks
    # end (the batches release blocks at a batch's end, the message reader when one is full)
    assert _metadata(tmp_path / "batched.mcap") == _metadata(tmp_path / "messages.mcap")


def _metadata(path: Path) -> list[tuple[str, dict[str, str]]]:
    with path.open("rb") as f:
        return [(m.name, dict(m.metadata)) for m in make_reader(f).iter_metadata()]
