"""The reorder window: inputs released in stamp order, late ones refused or counted."""

from __future__ import annotations

import numpy as np
import pytest

from lislam_cli.core.events import LandmarkFrame, LandmarkMap, TruthState
from lislam_cli.errors import LogError
from lislam_cli.run.reorder import Collector, CopyBatch, gather_spans, late_error, take_payloads
from lislam_cli.run.truth_batch import TruthArrays

MS = 1_000_000


def _frame(t: int, i: int) -> LandmarkFrame:
    return LandmarkFrame(t, np.array([i], np.int64), np.zeros((1, 3)))


def _truth(t: int) -> TruthState:
    return TruthState(t, np.eye(3), np.zeros(3), np.full(3, float(t)))


def test_release_is_in_stamp_order_and_keeps_the_window() -> None:
    c = Collector(window_ns=50 * MS, path="in.mcap", imu_topic="/imu")
    for t in (10, 30, 20):  # out of order within 50 ms
        c.imu("/imu", t * MS, [t, 0, 0, 0, 0, 9.8])
    c.frame("/tags", _frame(25 * MS, 1))
    c.frame("/tags", _frame(20 * MS, 2))
    for t in (100, 90, 160):
        c.imu("/imu", t * MS, [t, 0, 0, 0, 0, 9.8])
    r = c.release()  # everything before 160 - 50 = 110 ms
    assert (r.imu_stamps // MS).tolist() == [10, 20, 30, 90, 100]
    assert r.imu_values[:, 0].tolist() == [10.0, 20.0, 30.0, 90.0, 100.0]
    assert [f.ids[0] for _, f in r.frames] == [2, 1]
    assert r.imu_topic == "/imu"
    rest = c.release(final=True)
    assert (rest.imu_stamps // MS).tolist() == [160]
    assert rest.frames == []


def test_equal_stamps_keep_their_arrival_order() -> None:
    c = Collector(window_ns=0, path="in.mcap", imu_topic="/imu")
    c.frame("/a", _frame(5, 1))
    c.frame("/b", _frame(5, 2))
    c.imu("/imu", 5, [1, 0, 0, 0, 0, 0])
    c.imu_batch(np.array([5], np.int64), np.array([[2.0, 0, 0, 0, 0, 0]]))
    r = c.release(final=True)
    assert [(topic, int(f.ids[0])) for topic, f in r.frames] == [("/a", 1), ("/b", 2)]
    assert r.imu_values[:, 0].tolist() == [1.0, 2.0]


def test_an_input_older_than_the_window_is_an_error() -> None:
    c = Collector(window_ns=10 * MS, path="in.mcap", imu_topic="/imu")
    c.imu("/imu", 100 * MS, [0] * 6)
    c.imu("/imu", 90 * MS, [0] * 6)  # exactly the window: fine
    with pytest.raises(
        LogError, match=r"in\.mcap: topic /tags: stamp 0\.089000000 goes back 0\.011000 s"
    ):
        c.frame("/tags", _frame(89 * MS, 1))


def test_late_truth_is_counted_not_fatal() -> None:
    c = Collector(window_ns=10 * MS, path="in.mcap", imu_topic="/imu")
    c.imu("/imu", 100 * MS, [0] * 6)
    c.truth("/gt", _truth(50 * MS))  # too late: skipped
    c.truth("/gt", _truth(95 * MS))
    assert c.late_truth == 1
    r = c.release(final=True)
    assert (r.truths.stamps // MS).tolist() == [95]
    np.testing.assert_array_equal(r.truths.x[0], np.full(3, 95.0 * MS))


def test_prechecked_inputs_and_the_block_size() -> None:
    c = Collector(
        window_ns=10 * MS, path="in.mcap", imu_topic="/imu", block_events=4, prechecked=True
    )
    c.imu_batch(np.array([1, 2, 3], np.int64) * MS, np.zeros((3, 6)))
    c.advance(3 * MS)
    assert c.newest == 3 * MS
    assert not c.full
    c.true_map("/map", 2 * MS, LandmarkMap(2 * MS, np.array([7]), np.zeros((1, 3))))
    assert c.full
    c.release(final=True)
    assert not c.full
    c.truths(TruthArrays(np.array([1 * MS]), np.eye(3)[None], np.zeros((1, 3)), np.zeros((1, 3))))
    assert c.late_truth == 1  # older than what was released


def test_copies_are_batched_by_topic_in_stamp_order() -> None:
    c = Collector(window_ns=10, path="in.mcap", imu_topic="/imu")
    c.copy("/cam", 3, "sensor_msgs/msg/Image", b"ccc")
    c.copy("/cam", 1, "sensor_msgs/msg/Image", b"a")
    c.copy_batch(
        CopyBatch(
            "/tf",
            "tf2_msgs/msg/TFMessage",
            np.array([2], np.int64),
            np.frombuffer(b"bb", np.uint8),
            np.array([0, 2], np.int64),
        )
    )
    r = c.release(final=True)
    by = {b.topic: b for b in r.copies}
    assert by["/cam"].stamps.tolist() == [1, 3]
    assert bytes(by["/cam"].payload) == b"accc"
    assert by["/cam"].offsets.tolist() == [0, 1, 4]
    assert bytes(by["/tf"].payload) == b"bb"


def test_gather_spans_and_take_payloads() -> None:
    buf = np.frombuffer(b"abcdefghij", np.uint8)
    out, offsets = gather_spans(buf, np.array([7, 0, 3], np.int64), np.array([3, 2, 0], np.int64))
    assert bytes(out) == b"hijab"
    assert offsets.tolist() == [0, 3, 5, 5]
    payload, offs = take_payloads(buf, np.array([0, 2, 5, 10], np.int64), np.array([2, 0]))
    assert bytes(payload) == b"fghijab"
    assert offs.tolist() == [0, 5, 7]


def test_late_error_names_the_topic_and_the_window() -> None:
    err = late_error("x.bag", "/imu", 1_500_000_000, 2_000_000_000, 250 * MS)
    assert str(err) == (
        "x.bag: topic /imu: stamp 1.500000000 goes back 0.500000 s, "
        "more than the reorder window 0.25 s"
    )


def _released(c: Collector, bound_ms: int | None) -> list[tuple[str, str, list[int], bytes]]:
    if bound_ms is None:
        r = c.release(final=True)
    else:
        c.advance(bound_ms * MS + c.window_ns)  # release everything before bound_ms
        r = c.release()
    return [
        (b.topic, b.msgtype, b.stamps.tolist(), b.payload.tobytes() + b.offsets.tobytes())
        for b in r.copies
    ] + [("imu", "", r.imu_stamps.tolist(), r.imu_values.tobytes())]


def test_runs_hold_what_the_inputs_one_by_one_hold() -> None:
    rng = np.random.default_rng(4)
    k = 400
    stamps = np.sort(rng.integers(0, 40, k)) * MS  # many ties, in order
    stamps[rng.integers(0, k, 40)] -= 3 * MS  # some out of order, within the window
    kind = rng.integers(0, 4, k)  # 0 IMU; 1, 2 copies of two topics; 3 a copy one at a time
    names = {1: ("/gt/pose", "p"), 2: ("/gt/vel", "v"), 3: ("/odom", "o")}
    data = [bytes(rng.integers(0, 256, rng.integers(1, 9), dtype=np.uint8)) for _ in range(k)]
    values = rng.normal(size=(k, 6))
    one, runs = (Collector(50 * MS, "in.bag", "/imu") for _ in range(2))
    for j in range(k):
        if kind[j] == 0:
            one.imu("/imu", int(stamps[j]), values[j].tolist())
        else:
            one.copy(*names[int(kind[j])][:1], int(stamps[j]), names[int(kind[j])][1], data[j])
    j = 0
    while j < k:  # runs of IMU samples and copies of /gt/*, ended by each /odom copy
        if kind[j] == 3:
            runs.copy("/odom", int(stamps[j]), "o", data[j])
            j += 1
            continue
        end = j
        while end < k and kind[end] != 3:
            end += 1
        st = stamps[j:end]
        seqs, _ = runs.accept_run(st, lambda i: "/imu")
        imu = np.flatnonzero(kind[j:end] == 0)
        runs.imu_run(st[imu], seqs[imu], values[j:end][imu])
        cp = np.flatnonzero(kind[j:end] != 0)
        codes = np.array([runs.copy_code(*names[int(kind[j + i])]) for i in cp], dtype=np.int64)
        sizes = np.array([len(data[j + i]) for i in cp], dtype=np.int64)
        offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
        payload = np.frombuffer(b"".join(data[j + i] for i in cp), dtype=np.uint8)
        runs.copy_run(st[cp], seqs[cp], codes, payload, offsets)
        j = end
    assert runs.newest == one.newest
    for bound in (10, 25, None):
        assert _released(runs, bound) == _released(one, bound)
