"""ROS 1 bags without a usable index (killed recordings, cut copies): read record by
record up to the last complete message, the damage said, the run partial (exit code 5)."""

from __future__ import annotations

import struct
from pathlib import Path

import pytest
from rosbags.rosbag1 import Reader, Writer

from lislam_cli.config.runconfig import RunConfig
from lislam_cli.errors import LogError
from lislam_cli.logs.bag_recovery import RecoveredBag, needs_recovery, scan_bag
from lislam_cli.logs.read import log_format, open_log
from lislam_cli.msgs import typestore as schemas
from lislam_cli.run.pipeline import run_log
from lislam_cli.sim.scenarios import Figure8Scenario, simulate
from lislam_cli.sim.write import write_simulation

COMPRESSIONS = {
    "none": None,
    "bz2": Writer.CompressionFormat.BZ2,
    "lz4": Writer.CompressionFormat.LZ4,
}


def _write(path: Path, compression: str, n: int = 400, threshold: int = 4000) -> None:
    store = schemas.ros1_typestore()
    String = store.types["std_msgs/msg/String"]
    writer = Writer(path)
    fmt = COMPRESSIONS[compression]
    if fmt is not None:
        writer.set_compression(fmt)
    writer.chunk_threshold = threshold
    with writer:
        conns = [
            writer.add_connection(f"/t{k}", "std_msgs/msg/String", typestore=store)
            for k in range(2)
        ]
        for i in range(n):
            data = store.serialize_ros1(String(f"message {i:05d}"), "std_msgs/msg/String")
            writer.write(conns[i % 2], 1_000_000_000 + 1000 * i, data)


def _killed(data: bytes) -> bytes:
    """The bag as ``rosbag record`` leaves it when killed: no index, index_pos 0."""
    at = data.index(b"index_pos=") + len(b"index_pos=")
    (index_pos,) = struct.unpack_from("<Q", data, at)
    out = bytearray(data[:index_pos])
    out[at : at + 8] = bytes(8)
    return bytes(out)


def _texts(log: RecoveredBag) -> list[str]:
    return [m.msg.data for m in log.messages(["/t0", "/t1"])]


@pytest.mark.parametrize("compression", sorted(COMPRESSIONS))
def test_a_killed_recording_gives_every_flushed_message(tmp_path: Path, compression: str) -> None:
    bag = tmp_path / "a.bag"
    _write(bag, compression)
    killed = tmp_path / "a.bag.active"
    killed.write_bytes(_killed(bag.read_bytes()))
    assert log_format(killed) == "ros1"
    assert needs_recovery(killed)
    assert not needs_recovery(bag)
    with open_log(killed) as log:
        assert isinstance(log, RecoveredBag)
        assert _texts(log) == [f"message {i:05d}" for i in range(400)]
        assert log.topics()["/t0"].count == 200
        damage = log.damage
        assert damage is not None
        assert damage.partial
        assert "no index" in damage.reason
    with Reader(bag) as reader:  # the same messages as rosbags reads from the closed bag
        want = [(c.topic, t) for c, t, _ in reader.messages()]
    with open_log(killed) as log:
        assert sorted(log.log_times(["/t0", "/t1"])) == sorted(want)


@pytest.mark.parametrize("compression", sorted(COMPRESSIONS))
def test_a_cut_bag_gives_the_complete_messages_before_the_cut(
    tmp_path: Path, compression: str
) -> None:
    bag = tmp_path / "a.bag"
    _write(bag, compression)
    data = bag.read_bytes()
    cut = tmp_path / "cut.bag"
    counts = []
    head = 13 + 4104 + 64  # the magic, the bag header record (4 KB) and some
    for frac in (0.2, 0.45, 0.7, 0.95):
        cut.write_bytes(data[: head + int((len(data) - head) * frac)])
        with open_log(cut) as log:
            assert isinstance(log, RecoveredBag)
            texts = _texts(log)
            damage = log.damage
        assert texts == [f"message {i:05d}" for i in range(len(texts))]  # a prefix
        assert damage is not None
        assert damage.partial == (len(texts) < 400)  # cut in the index: nothing lost
        assert damage.messages == len(texts)
        assert "cut short" in damage.reason
        counts.append(len(texts))
    assert counts == sorted(counts)
    assert counts[-1] > 300
    if compression == "none":  # a chunk cut in its middle still gives its first messages
        cut.write_bytes(data[: head + int((len(data) - head) * 0.95)])
        assert scan_bag(cut).messages > 350


def test_nothing_readable_is_an_error(tmp_path: Path) -> None:
    bag = tmp_path / "a.bag"
    _write(bag, "none")
    cut = tmp_path / "cut.bag"
    for size in (0, 10, 100):
        cut.write_bytes(bag.read_bytes()[:size])
        with pytest.raises(LogError, match=r"cut\.bag"):
            open_log(cut)


def test_damage_inside_the_index_loses_nothing(tmp_path: Path) -> None:
    bag = tmp_path / "a.bag"
    _write(bag, "lz4")
    cut = tmp_path / "cut.bag"
    cut.write_bytes(bag.read_bytes()[:-20])  # the last chunk-info record cut
    with open_log(cut) as log:
        assert isinstance(log, RecoveredBag)
        assert len(_texts(log)) == 400
        assert log.damage is not None
        assert not log.damage.partial


@pytest.mark.slow  # test-time budget (issue 14): CI runs it (python -m pytest -m slow)
def test_lislam_run_on_a_killed_recording_is_partial(tmp_path: Path) -> None:
    bag = tmp_path / "f8.bag"
    write_simulation(simulate(Figure8Scenario(duration=3.0, seed=2)), bag, fmt="ros1")
    killed = tmp_path / "f8.bag.active"
    killed.write_bytes(_killed(bag.read_bytes()))
    result = run_log(killed, tmp_path / "out.mcap", RunConfig())
    assert result.partial is not None
    assert "no index" in result.partial
    assert any(str(killed) in w and "damaged at byte" in w for w in result.warnings)
    full = run_log(bag, tmp_path / "full.mcap", RunConfig())
    assert result.message_counts == full.message_counts
