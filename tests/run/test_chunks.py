"""The chunk-by-chunk read of indexed MCAP files (and the batch read of ROS 2 sqlite3 bags)
gives what the message reader gives."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from lislam_cli.msgs import typestore as schemas
from lislam_cli.run import chunks, pipeline
from lislam_cli.run.topics import ResolvedTopics
from tests.run import simlogs


def test_chunk_readable_unless_an_input_is_tf() -> None:
    topics = ResolvedTopics("/imu", "/tags", "/tf", None, None)
    types = {"/imu": schemas.IMU, "/tags": schemas.LANDMARK_ARRAY, "/tf": schemas.TF_MESSAGE}
    assert not chunks.chunk_readable(topics, types)
    types["/tf"] = schemas.POSE_STAMPED
    assert chunks.chunk_readable(topics, types)


def test_the_chunked_read_equals_the_message_read(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    used: list[int] = []
    real = chunks.ChunkRead.all

    def spy(self: chunks.ChunkRead, *args: object, **kwargs: object) -> int:
        done = real(self, *args, **kwargs)  # type: ignore[arg-type]
        used.append(done)
        return done

    monkeypatch.setattr(chunks.ChunkRead, "all", spy)
    a, fast = simlogs.run(simlogs.log("mcap"), tmp_path / "a.mcap")
    assert used  # the indexed MCAP file went chunk by chunk
    assert used[0] == sum(a.message_counts.values())
    with monkeypatch.context() as m:
        m.setattr(pipeline, "CHUNKED_READ", False)
        b, slow = simlogs.run(simlogs.log("ros2-sqlite3"), tmp_path / "b.mcap")
    assert len(used) == 1  # read message by message
    c, batched = simlogs.run(simlogs.log("ros2-sqlite3"), tmp_path / "c.mcap")
    assert len(used) == 2  # a ROS 2 sqlite3 bag in batches of rows (logs.db3_index)
    for other, run in ((b, slow), (c, batched)):
        assert a.message_counts == other.message_counts
        assert (a.start_ns, a.end_ns, a.landmarks) == (
            other.start_ns,
            other.end_ns,
            other.landmarks,
        )
        np.testing.assert_array_equal(fast.estimate.stamps_ns, run.estimate.stamps_ns)
        np.testing.assert_array_equal(fast.estimate.x, run.estimate.x)
        np.testing.assert_array_equal(fast.estimate.R, run.estimate.R)
        assert fast.truth is not None
        assert run.truth is not None
        np.testing.assert_array_equal(fast.truth.x, run.truth.x)
