"""Write a simulation as a log, in any input format and detection type lislam reads.

Topics: ``/imu`` (``sensor_msgs/Imu``, frame ``imu``); the landmark detections in the
camera frame on the detection type's usual topic (``msgs.detections.DETECTION_KINDS``:
``/landmarks`` for lislam's own ``LandmarkArray``, ``/fiducial_transforms``,
``/tag_detections``, ``/detections``); ``/tf_static`` (``tf2_msgs/TFMessage``, the camera
in the IMU frame, once at the first stamp); ``/groundtruth/pose``
(``geometry_msgs/PoseStamped``, frame ``world``), ``/groundtruth/velocity``
(``geometry_msgs/Vector3Stamped``, world-frame velocity) and ``/groundtruth/landmarks``
(the true map, once, at the first stamp).

Cameras: figure8's is the frame ``camera`` with the optical-frame rotation
``sim.scenarios.FORWARD_CAMERA`` at ``camera_offset`` (the simulator's in-memory events stay
in the IMU frame; they are moved to the camera frame here); EuRoC's is ``cam0`` at
``T_BS``. The paper's scenario has no camera: its landmarks stay in the IMU frame and it
writes no ``/tf_static``. Formats: ``logs.formats.FORMATS``; ``--detections apriltag`` writes
``apriltag_ros/AprilTagDetectionArray`` in ROS 1 bags and
``isaac_ros_apriltag_interfaces/AprilTagDetectionArray`` in ROS 2 logs (apriltag_ros has
no ROS 2 release with 3D poses).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from lislam_cli.core import so3
from lislam_cli.core.camera import PinholeCamera
from lislam_cli.core.events import GroundTruthPose, GroundTruthVelocity, ImuSample, LandmarkFrame
from lislam_cli.core.frames import StaticTransform, Transform, frame_to
from lislam_cli.errors import ConfigError
from lislam_cli.logs.formats import FORMATS, open_writer, ros_version
from lislam_cli.msgs import conversions, translate
from lislam_cli.msgs import typestore as schemas
from lislam_cli.msgs.detections import DETECTION_KINDS, detection_msg
from lislam_cli.msgs.pixel_tags import CAMERA_INFO, camera_info_msg, corners_msg
from lislam_cli.observer.gains import ROS_GRAVITY
from lislam_cli.sim.devset import DevSimulation
from lislam_cli.sim.euroc import EUROC_DEFECTS, EurocSimulation
from lislam_cli.sim.scenarios import FORWARD_CAMERA, Event, Figure8Scenario, Simulation
from lislam_cli.version import __version__

__all__ = [
    "CORNER_TOPICS",
    "SIM_CAMERA",
    "SIM_DETECTION_KINDS",
    "SIM_TAG_SIZE",
    "SIM_TOPICS",
    "default_log_name",
    "sim_camera",
    "static_transforms",
    "write_simulation",
]

SIM_TOPICS = {
    "imu": "/imu",
    "landmarks": "/landmarks",
    "ground_truth_pose": "/groundtruth/pose",
    "ground_truth_velocity": "/groundtruth/velocity",
    "ground_truth_map": "/groundtruth/landmarks",
    "tf_static": "/tf_static",
}
CAMERA_FRAME = "camera"


#: ``--detections corners``: the corners' and the camera info's topics.
CORNER_TOPICS = ("/camera/tags", "/camera/camera_info")
SIM_DETECTION_KINDS = {**DETECTION_KINDS, "corners": CORNER_TOPICS[0]}
SIM_TAG_SIZE = 0.2  # [m] the side of the simulated tags (corners)
#: The camera of corners without intrinsics: 1280 x 1024, 100 degrees across, plumb_bob.
SIM_CAMERA = PinholeCamera(540.0, 540.0, 640.0, 512.0, (-0.05, 0.01, 0.0005, -0.0003, 0.0))
SIM_RESOLUTION = (1280, 1024)


def default_log_name(stem: str, fmt: str) -> Path:
    """``stem.mcap``, ``stem.bag`` or the ROS 2 bag directory ``stem``."""
    if fmt in ("mcap", "mcap-json"):
        return Path(f"{stem}.mcap")
    if fmt == "ros1":
        return Path(f"{stem}.bag")
    return Path(stem)


AnySimulation = Simulation | EurocSimulation | DevSimulation


def static_transforms(sim: AnySimulation) -> tuple[StaticTransform, ...]:
    """The camera transforms a written log carries in ``/tf_static``."""
    if isinstance(sim, EurocSimulation | DevSimulation):
        return sim.static_transforms
    if isinstance(sim.scenario, Figure8Scenario):
        imu = "imu"
        camera = Transform.of(FORWARD_CAMERA, sim.scenario.camera_offset)
        return (StaticTransform(imu, CAMERA_FRAME, camera),)
    return ()


def sim_camera(sim: AnySimulation) -> tuple[PinholeCamera, tuple[int, int]]:
    """The camera model and resolution that ``--detections corners`` projects with: EuRoC's
    intrinsics (no distortion: the simulation keeps none) when given, else ``SIM_CAMERA``."""
    edges = static_transforms(sim)
    frame = edges[0].child if edges else ""
    if isinstance(sim, EurocSimulation):
        model = sim.camera_model
        if model.intrinsics is not None and model.resolution is not None:
            fu, fv, cu, cv = model.intrinsics
            return PinholeCamera(fu, fv, cu, cv, frame_id=frame), model.resolution
    return dataclasses.replace(SIM_CAMERA, frame_id=frame), SIM_RESOLUTION


def _events(sim: AnySimulation) -> Iterator[Event]:
    """The events as the log holds them: landmark frames in the camera frame."""
    if isinstance(sim, EurocSimulation | DevSimulation) or not isinstance(
        sim.scenario, Figure8Scenario
    ):
        yield from sim.events()
        return
    (camera,) = static_transforms(sim)
    to_camera = camera.transform.inverse()
    for ev in sim.events():
        yield frame_to(ev, to_camera, camera.child) if isinstance(ev, LandmarkFrame) else ev


def _scenario_yaml(sim: AnySimulation) -> str:
    if isinstance(sim, DevSimulation):
        dev = dataclasses.asdict(sim.scenario)
        dev["gravity"] = [float(c) for c in ROS_GRAVITY.vector]
        dev["kind"] = type(sim.scenario).__name__
        return yaml.safe_dump(dev, sort_keys=True)
    if isinstance(sim, EurocSimulation):
        sc = sim.scenario
        data: dict[str, Any] = {
            f.name: getattr(sc, f.name)
            for f in dataclasses.fields(sc)
            if f.name not in ("imu", "groundtruth", "camera")
            and not (f.name in EUROC_DEFECTS and getattr(sc, f.name) == f.default)
        }
        data["inputs"] = dict(sim.inputs)
        data["kind"] = type(sc).__name__
        return yaml.safe_dump(data, sort_keys=True)
    data = dataclasses.asdict(sim.scenario)
    data["gravity"] = [float(c) for c in sim.scenario.gravity.vector]
    data["kind"] = type(sim.scenario).__name__
    return yaml.safe_dump(data, sort_keys=True)


def _tf_static(edges: tuple[StaticTransform, ...], stamp_ns: int) -> dict[str, Any]:
    sec, nanosec = divmod(stamp_ns, 1_000_000_000)
    items = []
    for e in edges:
        t = e.transform
        q = so3.to_quaternion_xyzw(t.rotation)
        items.append(
            {
                "header": {"stamp": {"sec": sec, "nanosec": nanosec}, "frame_id": e.parent},
                "child_frame_id": e.child,
                "transform": {
                    "translation": dict(zip("xyz", (float(c) for c in t.translation), strict=True)),
                    "rotation": dict(zip("xyzw", (float(c) for c in q), strict=True)),
                },
            }
        )
    return {"transforms": items}


def write_simulation(
    sim: AnySimulation,
    path: Path,
    *,
    force: bool = False,
    fmt: str = "mcap",
    detections: str = "lislam",
    pixel_noise: float = 0.3,
) -> int:
    """Write every event of ``sim`` to ``path`` in ``fmt``; returns the number of conversions.

    ``detections="corners"``: each frame's tags (side ``SIM_TAG_SIZE``, facing the camera
    with a tilt per id) as pixel corners with noise ``pixel_noise`` [px], and a
    ``CameraInfo`` at each frame (``sim_camera``); tags outside the image are not seen."""
    if fmt not in FORMATS:
        raise ConfigError(f"unknown log format {fmt!r} (one of {', '.join(FORMATS)})")
    if detections not in SIM_DETECTION_KINDS:
        raise ConfigError(
            f"unknown detection type {detections!r} (one of {', '.join(SIM_DETECTION_KINDS)})"
        )
    version = ros_version(fmt)
    store = schemas.ros1_typestore() if version == 1 else schemas.typestore()
    topic = SIM_DETECTION_KINDS[detections]
    edges = static_transforms(sim)
    corners = sim_camera(sim) if detections == "corners" else None
    if detections == "corners" and not edges:
        raise ConfigError("--detections corners needs a camera: figure8, euroc or a dev case")
    rng = np.random.default_rng(0)  # the corners' pixel noise (deterministic)
    count = 0
    with open_writer(Path(path), fmt, force=force) as writer:
        m = sim.true_map
        if edges:
            tf = translate.build(_tf_static(edges, m.stamp_ns), schemas.TF_MESSAGE, store)
            writer.write(SIM_TOPICS["tf_static"], schemas.TF_MESSAGE, tf, m.stamp_ns)
            count += 1
        writer.write(
            SIM_TOPICS["ground_truth_map"],
            schemas.LANDMARK_ARRAY,
            conversions.landmarks_to_msg(m.stamp_ns, m.frame_id, m.ids, m.positions),
            m.stamp_ns,
        )
        count += 1
        for ev in _events(sim):
            if isinstance(ev, ImuSample):
                writer.write(
                    SIM_TOPICS["imu"], schemas.IMU, conversions.imu_to_msg(ev), ev.stamp_ns
                )
            elif isinstance(ev, LandmarkFrame) and corners is not None:
                camera, resolution = corners
                info = camera_info_msg(camera, resolution, ev.stamp_ns, version)
                msg = translate.build(info, CAMERA_INFO, store)
                writer.write(CORNER_TOPICS[1], CAMERA_INFO, msg, ev.stamp_ns)
                typename, plain = corners_msg(
                    ev, camera, SIM_TAG_SIZE, resolution, pixel_noise, rng, version
                )
                msg = translate.build(plain, typename, store)
                writer.write(topic, typename, msg, ev.stamp_ns)
                count += 1
            elif isinstance(ev, LandmarkFrame):
                typename, plain = detection_msg(detections, ev, version)
                msg = translate.build(plain, typename, store)
                writer.write(topic, typename, msg, ev.stamp_ns)
            elif isinstance(ev, GroundTruthPose):
                msg = conversions.pose_stamped_msg(
                    ev.stamp_ns, ev.frame_id, ev.rotation, ev.position
                )
                writer.write(
                    SIM_TOPICS["ground_truth_pose"], schemas.POSE_STAMPED, msg, ev.stamp_ns
                )
            elif isinstance(ev, GroundTruthVelocity):
                msg = conversions.vector3_stamped_msg(ev.stamp_ns, ev.frame_id, ev.velocity)
                writer.write(
                    SIM_TOPICS["ground_truth_velocity"], schemas.VECTOR3_STAMPED, msg, ev.stamp_ns
                )
            count += 1
        writer.add_metadata(
            "lislam_simulation", {"version": __version__, "scenario": _scenario_yaml(sim)}
        )
    return count
