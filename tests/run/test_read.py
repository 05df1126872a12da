"""The read loop: bytes decoded straight (CDR logs) or messages decoded (others), the
same inputs either way; errors of a block named by the log and topic."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from lislam_cli.core.events import ImuSample
from lislam_cli.errors import LogError, ObserverError
from lislam_cli.observer.blocks import IMU, NonFiniteEstimateError
from lislam_cli.run import pipeline
from lislam_cli.run.read import Feed, Read
from lislam_cli.run.reorder import Collector, Released
from tests.run import simlogs


def test_raw_and_decoded_reads_give_the_same_run(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    paths: list[bool] = []
    real = Read.all

    def spy(self: Read, *args: object, **kwargs: object) -> int:
        paths.append(self.raw_reader is not None)
        return real(self, *args, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(Read, "all", spy)
    monkeypatch.setattr(pipeline, "CHUNKED_READ", False)  # not the batch read of sqlite3 bags
    a, raw = simlogs.run(simlogs.log("ros2-sqlite3"), tmp_path / "a.mcap")  # CDR: bytes decoded
    b, decoded = simlogs.run(simlogs.log("mcap-json"), tmp_path / "b.mcap")  # JSON: messages
    assert paths == [True, False]
    assert a.message_counts == b.message_counts
    np.testing.assert_array_equal(raw.estimate.stamps_ns, decoded.estimate.stamps_ns)
    np.testing.assert_allclose(raw.estimate.x, decoded.estimate.x, rtol=0, atol=1e-12)
    assert raw.errors is not None
    assert decoded.errors is not None
    for name in ("reduced_attitude", "body_velocity", "max_landmark", "position"):
        have, want = getattr(decoded.errors, name), getattr(raw.errors, name)
        np.testing.assert_allclose(have, want, rtol=0, atol=1e-12, err_msg=name)


class _Sink:
    def __init__(self, err: Exception) -> None:
        self.err = err

    def process(self, block: Released) -> None:
        raise self.err


def _block() -> Released:
    c = Collector(0, "in.mcap", "/imu")
    c.imu("/imu", 5, [0.0] * 6)
    return c.release(final=True)


def test_feed_names_the_log_and_topic_of_a_failed_block() -> None:
    collector = Collector(0, "in.mcap", "/imu")
    bad = Feed(None, collector, _Sink(NonFiniteEstimateError(5, IMU)), Path("in.mcap"))  # type: ignore[arg-type]
    message = r"in\.mcap: topic /imu: at .*: the estimate is no longer finite after this IMU sample"
    with pytest.raises(LogError, match=message):
        bad.process(_block())
    other = Feed(None, collector, _Sink(ObserverError("gains")), Path("in.mcap"))  # type: ignore[arg-type]
    with pytest.raises(ObserverError, match=r"^in\.mcap: gains$"):
        other.process(_block())


def test_feed_says_which_filter_diverged() -> None:
    """A filter's non-finite estimate is its divergence, not the log's values: the message
    names the filter, why a filter can be lost, and the observer."""
    collector = Collector(0, "in.mcap", "/imu")
    err = NonFiniteEstimateError(5, IMU, "the invariant EKF")
    bad = Feed(None, collector, _Sink(err), Path("in.mcap"))  # type: ignore[arg-type]
    with pytest.raises(LogError) as caught:
        bad.process(_block())
    text = str(caught.value)
    assert "no longer finite after this IMU sample (the invariant EKF diverged:" in text
    assert "start far from the truth" in text
    assert "observer converges from any start" in text
    assert "absurd" not in text


def test_feed_puts_events_in_the_collector() -> None:
    collector = Collector(0, "in.mcap", "/imu")
    feed = Feed(None, collector, _Sink(RuntimeError()), Path("in.mcap"))  # type: ignore[arg-type]
    sample = ImuSample(7, np.array([1.0, 2.0, 3.0]), np.array([4.0, 5.0, 6.0]))
    feed.events("/imu", [(7, 0, sample)], None)
    r = collector.release(final=True)
    assert r.imu_stamps.tolist() == [7]
    assert r.imu_values.tolist() == [[1.0, 2.0, 3.0, 4.0, 5.0, 6.0]]
