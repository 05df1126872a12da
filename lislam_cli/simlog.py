"""Write a simulation as a log: MCAP, ros2 profile, CDR (readable with no lislam code).

Topics: ``/imu`` (``sensor_msgs/msg/Imu``, frame ``imu``), ``/landmarks``
(``lislam_msgs/msg/LandmarkArray``, measurements in the body frame), ``/groundtruth/pose``
(``geometry_msgs/msg/PoseStamped``, frame ``world``), ``/groundtruth/velocity``
(``geometry_msgs/msg/Vector3Stamped``, world-frame velocity) and ``/groundtruth/landmarks``
(the true map, once, at the first stamp).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import yaml

from . import __version__, messages, schemas
from .events import GroundTruthPose, GroundTruthVelocity, ImuSample, LandmarkFrame
from .logwrite import McapLogWriter
from .simulate import Simulation

__all__ = ["SIM_TOPICS", "write_simulation"]

SIM_TOPICS = {
    "imu": "/imu",
    "landmarks": "/landmarks",
    "ground_truth_pose": "/groundtruth/pose",
    "ground_truth_velocity": "/groundtruth/velocity",
    "ground_truth_map": "/groundtruth/landmarks",
}


def _scenario_yaml(sim: Simulation) -> str:
    data = dataclasses.asdict(sim.scenario)
    gravity = sim.scenario.gravity
    data["gravity"] = [float(c) for c in gravity.vector]
    data["kind"] = type(sim.scenario).__name__
    return yaml.safe_dump(data, sort_keys=True)


def write_simulation(sim: Simulation, path: Path, *, force: bool = False) -> int:
    """Write every event of ``sim`` to ``path``; returns the number of messages."""
    count = 0
    with McapLogWriter(Path(path), force=force) as writer:
        m = sim.true_map
        writer.write(
            SIM_TOPICS["ground_truth_map"],
            schemas.LANDMARK_ARRAY,
            messages.landmarks_to_msg(m.stamp_ns, m.frame_id, m.ids, m.positions),
            m.stamp_ns,
        )
        count += 1
        for ev in sim.events():
            if isinstance(ev, ImuSample):
                writer.write(SIM_TOPICS["imu"], schemas.IMU, messages.imu_to_msg(ev), ev.stamp_ns)
            elif isinstance(ev, LandmarkFrame):
                msg = messages.landmarks_to_msg(ev.stamp_ns, ev.frame_id, ev.ids, ev.positions)
                writer.write(SIM_TOPICS["landmarks"], schemas.LANDMARK_ARRAY, msg, ev.stamp_ns)
            elif isinstance(ev, GroundTruthPose):
                msg = messages.pose_stamped_msg(ev.stamp_ns, ev.frame_id, ev.rotation, ev.position)
                writer.write(
                    SIM_TOPICS["ground_truth_pose"], schemas.POSE_STAMPED, msg, ev.stamp_ns
                )
            elif isinstance(ev, GroundTruthVelocity):
                msg = messages.vector3_stamped_msg(ev.stamp_ns, ev.frame_id, ev.velocity)
                writer.write(
                    SIM_TOPICS["ground_truth_velocity"], schemas.VECTOR3_STAMPED, msg, ev.stamp_ns
                )
            count += 1
        writer.add_metadata(
            "lislam_simulation", {"version": __version__, "scenario": _scenario_yaml(sim)}
        )
    return count
