"""The immutable values that flow from a log to the observer and out again.

Every stamp is an integer number of nanoseconds from the log (never the wall clock).
Vectors are float64 numpy arrays; frames name the ROS ``frame_id`` they are expressed in.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "Event",
    "EventKind",
    "GroundTruthPose",
    "GroundTruthVelocity",
    "ImuSample",
    "LandmarkFrame",
    "LandmarkMap",
    "TruthState",
]

Array = NDArray[np.float64]
IdArray = NDArray[np.int64]


class EventKind(IntEnum):
    """What an event is; also the order of events that share a stamp (the reorder window
    releases them in this order, the observer's block loop processes them in it)."""

    MAP = 0  # a true map (ground truth): before everything at its stamp
    IMU = 1  # an IMU sample: propagate
    TRUTH = 2  # a ground-truth stamp: the estimate is queried there, not changed
    FRAME = 3  # a landmark frame: correct


@dataclass(frozen=True)
class ImuSample:
    """One IMU message: gyro ``Omega`` [rad/s] and proper acceleration ``a`` [m/s^2]."""

    stamp_ns: int
    gyro: Array
    accel: Array
    frame_id: str = ""


@dataclass(frozen=True)
class LandmarkFrame:
    """One landmark frame: ``ids[j]`` measured at ``positions[j]`` (y_i of eq. (3)).

    ``positions`` has shape ``(m, 3)`` and is expressed in ``frame_id``;
    ``covariances`` (``(m, 3, 3)`` [m^2], in the same frame) is each detection's
    uncertainty where the input gives one (``None``: the run's constant noise model).
    """

    stamp_ns: int
    ids: IdArray
    positions: Array
    frame_id: str = ""
    covariances: Array | None = None


@dataclass(frozen=True)
class LandmarkMap:
    """A set of landmark positions in a world frame (the true map, or the estimate)."""

    stamp_ns: int
    ids: IdArray
    positions: Array
    frame_id: str = ""


@dataclass(frozen=True)
class GroundTruthPose:
    """The true attitude ``R`` and position ``x`` of the body (IMU) frame."""

    stamp_ns: int
    rotation: Array
    position: Array
    frame_id: str = ""


@dataclass(frozen=True)
class GroundTruthVelocity:
    """The true velocity ``v`` of the body, expressed in the world frame ``frame_id``."""

    stamp_ns: int
    velocity: Array
    frame_id: str = ""


Event = ImuSample | LandmarkFrame | GroundTruthPose | GroundTruthVelocity
"""What a simulation or a log yields to the estimator, in stamp order."""


def empty_ids() -> IdArray:
    """An empty id array (helper for frames with no landmark)."""
    return np.zeros(0, dtype=np.int64)


@dataclass(frozen=True)
class TruthState:
    """The true ``(R, v, x)`` of the IMU at one stamp (from the log's ground truth)."""

    stamp_ns: int
    R: Array
    v: Array
    x: Array
