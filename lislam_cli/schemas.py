"""Message types: the rosbags type store with lislam's own ``lislam_msgs`` registered.

The ``.msg`` files live in ``schemas/`` at the top of the source tree; the wheel ships
them as the data package ``lislam_cli._schemas``.
"""

from __future__ import annotations

import functools
from importlib import resources
from importlib.resources.abc import Traversable
from pathlib import Path

from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

__all__ = [
    "IMU",
    "INNOVATION",
    "LANDMARK",
    "LANDMARK_ARRAY",
    "LISLAM_TYPES",
    "OBSERVER_ERRORS",
    "ODOMETRY",
    "POSE_STAMPED",
    "VECTOR3_STAMPED",
    "msgdef",
    "normalize_msgtype",
    "schema_text",
    "typestore",
]

IMU = "sensor_msgs/msg/Imu"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
ODOMETRY = "nav_msgs/msg/Odometry"
VECTOR3_STAMPED = "geometry_msgs/msg/Vector3Stamped"
LANDMARK = "lislam_msgs/msg/Landmark"
LANDMARK_ARRAY = "lislam_msgs/msg/LandmarkArray"
OBSERVER_ERRORS = "lislam_msgs/msg/ObserverErrors"
INNOVATION = "lislam_msgs/msg/Innovation"  # proposed output topic /lislam/innovation

#: The types defined by ``schemas/lislam_msgs/msg/*.msg``.
LISLAM_TYPES = (LANDMARK, LANDMARK_ARRAY, OBSERVER_ERRORS, INNOVATION)


def _schema_root() -> Traversable:
    """The installed data package, or ``schemas/`` next to the package in a source tree."""
    try:
        return resources.files("lislam_cli._schemas")
    except ModuleNotFoundError:
        return Path(__file__).resolve().parent.parent / "schemas"


def schema_text(relpath: str) -> str:
    """The text of a file under ``schemas/``, e.g. ``lislam_msgs/msg/Landmark.msg``."""
    node = _schema_root()
    for part in relpath.split("/"):
        node = node / part
    return node.read_text(encoding="utf-8")


def normalize_msgtype(name: str) -> str:
    """ROS 2 spelling of a type name: ``sensor_msgs/Imu`` -> ``sensor_msgs/msg/Imu``."""
    parts = name.split("/")
    if len(parts) == 2:
        return f"{parts[0]}/msg/{parts[1]}"
    return name


@functools.cache
def typestore() -> Typestore:
    """The ROS 2 Humble type store with the ``lislam_msgs`` types registered (shared)."""
    store = get_typestore(Stores.ROS2_HUMBLE)
    types = {}
    for name in LISLAM_TYPES:
        package, _, short = name.split("/")
        types.update(get_types_from_msg(schema_text(f"{package}/msg/{short}.msg"), name))
    store.register(types)
    return store


@functools.cache
def msgdef(typename: str) -> str:
    """The ``ros2msg`` schema text of ``typename`` (with its dependencies) for MCAP."""
    text: str = typestore().generate_msgdef(typename, ros_version=2)[0]
    return text
