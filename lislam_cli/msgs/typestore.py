"""Message types: the rosbags type store with lislam's own ``lislam_msgs`` registered.

The ``.msg`` files live in ``schemas/`` at the top of the source tree; the wheel ships
them as the data package ``lislam_cli._schemas``.
"""

from __future__ import annotations

import functools
from importlib import resources
from importlib.resources.abc import Traversable
from pathlib import Path
from typing import Any

from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

__all__ = [
    "APRILTAG_ROS_ARRAY",
    "DETECTION3D_ARRAY",
    "FIDUCIAL_TRANSFORM_ARRAY",
    "IMU",
    "IMU_BIAS",
    "INNOVATION",
    "ISAAC_APRILTAG_ARRAY",
    "LANDMARK",
    "LANDMARK_ARRAY",
    "LISLAM_TYPES",
    "MARKER_ARRAY",
    "OBSERVER_ERRORS",
    "ODOMETRY",
    "PATH",
    "POINT_CLOUD2",
    "POSE_STAMPED",
    "TF_MESSAGE",
    "TRANSFORM_STAMPED",
    "VECTOR3_STAMPED",
    "msgdef",
    "normalize_msgtype",
    "ros1_typestore",
    "schema_text",
    "third_party_types",
    "typestore",
]

IMU = "sensor_msgs/msg/Imu"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
ODOMETRY = "nav_msgs/msg/Odometry"
VECTOR3_STAMPED = "geometry_msgs/msg/Vector3Stamped"
TRANSFORM_STAMPED = "geometry_msgs/msg/TransformStamped"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"
MARKER_ARRAY = "visualization_msgs/msg/MarkerArray"
PATH = "nav_msgs/msg/Path"
POINT_CLOUD2 = "sensor_msgs/msg/PointCloud2"
# Third-party detection types (definitions in schemas/third_party/ros{1,2}/).
FIDUCIAL_TRANSFORM_ARRAY = "fiducial_msgs/msg/FiducialTransformArray"
APRILTAG_ROS_ARRAY = "apriltag_ros/msg/AprilTagDetectionArray"
ISAAC_APRILTAG_ARRAY = "isaac_ros_apriltag_interfaces/msg/AprilTagDetectionArray"
DETECTION3D_ARRAY = "vision_msgs/msg/Detection3DArray"
LANDMARK = "lislam_msgs/msg/Landmark"
LANDMARK_ARRAY = "lislam_msgs/msg/LandmarkArray"
OBSERVER_ERRORS = "lislam_msgs/msg/ObserverErrors"
INNOVATION = "lislam_msgs/msg/Innovation"
IMU_BIAS = "lislam_msgs/msg/ImuBias"

#: The types defined by ``schemas/lislam_msgs/msg/*.msg``.
LISLAM_TYPES = (LANDMARK, LANDMARK_ARRAY, OBSERVER_ERRORS, INNOVATION, IMU_BIAS)


def _schema_root() -> Traversable:
    """The installed data package, or ``schemas/`` next to the package in a source tree."""
    try:
        return resources.files("lislam_cli._schemas")
    except ModuleNotFoundError:
        return Path(__file__).resolve().parent.parent.parent / "schemas"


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


def _lislam_types() -> dict[str, Any]:
    types: dict[str, Any] = {}
    for name in LISLAM_TYPES:
        package, _, short = name.split("/")
        types.update(get_types_from_msg(schema_text(f"{package}/msg/{short}.msg"), name))
    return types


@functools.cache
def third_party_types(ros_version: int) -> tuple[str, ...]:
    """The type names shipped in ``schemas/third_party/ros<ros_version>/<pkg>/msg/``."""
    root = _schema_root() / "third_party" / f"ros{ros_version}"
    names = []
    for package in root.iterdir():
        msg_dir = package / "msg"
        if package.is_dir() and msg_dir.is_dir():
            names += [
                f"{package.name}/msg/{f.name.removesuffix('.msg')}"
                for f in msg_dir.iterdir()
                if f.name.endswith(".msg")
            ]
    return tuple(sorted(names))


def _third_party(ros_version: int) -> dict[str, Any]:
    types: dict[str, Any] = {}
    for name in third_party_types(ros_version):
        package, _, short = name.split("/")
        text = schema_text(f"third_party/ros{ros_version}/{package}/msg/{short}.msg")
        types.update(get_types_from_msg(text, name))
    return types


@functools.cache
def typestore() -> Typestore:
    """The ROS 2 Humble type store with ``lislam_msgs`` and the third-party detection
    types of ``schemas/third_party/ros2`` registered (shared; also the default for logs
    that carry no definitions, such as ROS 2 Humble sqlite3 bags)."""
    store = get_typestore(Stores.ROS2_HUMBLE)
    store.register(_lislam_types())
    store.register(_third_party(2))
    return store


@functools.cache
def ros1_typestore() -> Typestore:
    """The ROS 1 Noetic type store with ``lislam_msgs``, ``tf2_msgs`` and the third-party
    types of ``schemas/third_party/ros1`` (for writing ROS 1 bags)."""
    store = get_typestore(Stores.ROS1_NOETIC)
    store.register(_lislam_types())
    store.register(_third_party(1))
    return store


@functools.cache
def msgdef(typename: str) -> str:
    """The ``ros2msg`` schema text of ``typename`` (with its dependencies) for MCAP."""
    text: str = typestore().generate_msgdef(typename, ros_version=2)[0]
    return text
