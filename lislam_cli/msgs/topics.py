"""The topics ``lislam run`` writes: one source for the writer, the reader and the docs."""

__all__ = [
    "CLOUD_TOPIC",
    "ERRORS_TOPIC",
    "IMU_BIAS_TOPIC",
    "INNOVATION_TOPIC",
    "LANDMARKS_TOPIC",
    "MARKERS_TOPIC",
    "ODOMETRY_TOPIC",
    "PATH_TOPIC",
    "POSE_TOPIC",
    "SMOOTHED_BIAS_TOPIC",
    "SMOOTHED_ERRORS_TOPIC",
    "SMOOTHED_LANDMARKS_TOPIC",
    "SMOOTHED_ODOMETRY_TOPIC",
    "SMOOTHED_POSE_TOPIC",
    "TF_STATIC_TOPIC",
    "TF_TOPIC",
    "TRUTH_MARKERS_TOPIC",
    "TRUTH_PATH_TOPIC",
    "TRUTH_POSE_TOPIC",
    "TRUTH_VELOCITY_TOPIC",
]

POSE_TOPIC = "/lislam/pose"
ODOMETRY_TOPIC = "/lislam/odometry"
LANDMARKS_TOPIC = "/lislam/landmarks"
ERRORS_TOPIC = "/lislam/errors"
TRUTH_POSE_TOPIC = "/lislam/groundtruth/pose"
TRUTH_VELOCITY_TOPIC = "/lislam/groundtruth/velocity"
INNOVATION_TOPIC = "/lislam/innovation"
IMU_BIAS_TOPIC = "/lislam/imu_bias"
TF_TOPIC = "/tf"
TF_STATIC_TOPIC = "/tf_static"
PATH_TOPIC = "/lislam/path"
TRUTH_PATH_TOPIC = "/lislam/groundtruth/path"
MARKERS_TOPIC = "/lislam/landmarks/markers"
CLOUD_TOPIC = "/lislam/landmarks/cloud"  # PointCloud2 of the map, with the markers
TRUTH_MARKERS_TOPIC = "/lislam/groundtruth/landmarks/markers"

# the offline smoother's refinement (``smoother/``), beside the observer's
SMOOTHED_POSE_TOPIC = "/lislam/smoothed/pose"
SMOOTHED_ODOMETRY_TOPIC = "/lislam/smoothed/odometry"
SMOOTHED_LANDMARKS_TOPIC = "/lislam/smoothed/landmarks"  # the map, once, at the last keyframe
SMOOTHED_BIAS_TOPIC = "/lislam/smoothed/imu_bias"  # ImuBias, per keyframe
SMOOTHED_ERRORS_TOPIC = "/lislam/smoothed/errors"
