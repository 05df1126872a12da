"""The streaming parts of ``lislam run``: bounded reordering and bounded truth assembly."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from lislam_cli.errors import LogError
from lislam_cli.evaluation import TruthState
from lislam_cli.events import GroundTruthVelocity
from lislam_cli.groundtruth import MAX_PENDING_VELOCITIES, BodyPose, TruthAssembler
from lislam_cli.pipeline import _Queued, _Reorder


def test_reorder_releases_everything_older_than_the_window() -> None:
    r = _Reorder(window_ns=10, path=Path("x.bag"))
    released: list[int] = []
    for k in range(2000):
        stamp = 3 * k + (2 if k % 2 else 0)  # slightly out of order, within the window
        released += [q.stamp_ns for q in r.push(_Queued(stamp, 1, k, "/t", None))]
        assert len(released) >= k - 5  # at most a window's worth is held back
    released += [q.stamp_ns for q in r.flush()]
    assert released == sorted(released)
    assert len(released) == 2000


def test_reorder_rejects_inputs_older_than_released_but_skips_late_truth() -> None:
    r = _Reorder(window_ns=10, path=Path("x.bag"))
    list(r.push(_Queued(100, 1, 0, "/imu", None)))
    list(r.push(_Queued(200, 1, 1, "/imu", None)))  # releases 100
    truth = TruthState(50, np.eye(3), np.zeros(3), np.zeros(3))
    assert list(r.push(_Queued(50, 2, 2, "/gt", truth))) == []
    assert r.late_truth == 1
    with pytest.raises(LogError, match=r"x\.bag: topic /imu: stamp 0\.000000050 goes back"):
        list(r.push(_Queued(50, 1, 3, "/imu", None)))


def test_velocities_without_poses_stay_bounded() -> None:
    a = TruthAssembler(True)
    for k in range(MAX_PENDING_VELOCITIES + 100):
        a.add_velocity(GroundTruthVelocity(k, np.array([1.0, 0.0, 0.0]), "w"))
    pose = BodyPose(MAX_PENDING_VELOCITIES + 99, "w", "", np.eye(3), np.zeros(3))
    assert a.add_pose(pose) == []
    (t,) = a.finish()  # its velocity survived: the oldest were dropped
    assert t.v.tolist() == [1.0, 0.0, 0.0]
