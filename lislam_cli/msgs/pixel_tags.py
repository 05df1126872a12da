"""Tags seen as pixel corners: decoded, and turned into 3D positions with the camera model.

=============================================== =================================================
type                                            id, family, corners
=============================================== =================================================
``apriltag_msgs/msg/ApriltagArrayStamped``      ``apriltags[j].id``, ``.family``, ``.corners[4]``
(ROS 1, tagslam's)                              (``geometry_msgs/Point``: x, y)
``apriltag_msgs/msg/AprilTagDetectionArray``    ``detections[j].id``, ``.family``, ``.corners[4]``
(ROS 2 ``apriltag_ros``)                        (x, y; or the older flat ``float64[8]``), and
                                                ``.homography`` (decoded, not used: the corners
                                                carry the same information)
``fiducial_msgs/msg/FiducialArray`` (ArUco)     ``fiducial_id``, no family, ``x0 y0 ... x3 y3``
=============================================== =================================================

The intrinsics are ``sensor_msgs/CameraInfo``'s (:func:`camera_from_msg`; ROS 1's
``K``/``D`` or ROS 2's ``k``/``d``) or the configuration's; the corners are taken as raw
(distorted) pixels. Each tag's pose comes from ``core.ippe`` with its side from
:class:`TagSizes`; the tag's centre is the landmark. A tag is dropped, and counted by
reason, when its shortest image side is below ``min_side`` pixels (``too small``), its
pose reprojects its corners worse than ``max_reprojection`` pixels RMS (``not a square``:
a bad detection, a wrong camera model) or its plane is tilted more than ``max_tilt``
degrees from the line of sight (``too oblique``: the corners then fix the range poorly).

Each kept position carries the covariance of pixel noise ``sigma`` [px] propagated to
first order (:func:`corner_covariance`): ``sigma d / (2 f)`` across the line of sight
(the centre is fixed by four corners) and ``sigma d^2 / (f s)`` along it (the range comes
from the apparent size ``f s / d``), for range ``d``, focal length ``f`` [px] and side
``s`` [m]. ``tests/core/test_ippe.py`` checks both against the solver's errors under
noise (RMS ratios about 1.0 and 1.07 for tags tilted up to about 30 degrees).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from lislam_cli.core import exact
from lislam_cli.core.camera import PinholeCamera
from lislam_cli.core.events import LandmarkFrame
from lislam_cli.core.frames import normalize_frame
from lislam_cli.core.ippe import square_corners, square_poses
from lislam_cli.errors import ConfigError, LogError
from lislam_cli.msgs.conversions import format_stamp, stamp_to_ns

__all__ = [
    "APRILTAG_ROS2_ARRAY",
    "CAMERA_INFO",
    "DROP_REASONS",
    "FIDUCIAL_ARRAY",
    "PIXEL_TYPES",
    "TAGSLAM_ARRAY",
    "CornerRules",
    "PixelTags",
    "TagSizes",
    "camera_from_msg",
    "camera_info_msg",
    "corner_covariance",
    "corners_msg",
    "frame_from_corners",
    "pixel_tags_from_msg",
]

Array = NDArray[np.float64]

TAGSLAM_ARRAY = "apriltag_msgs/msg/ApriltagArrayStamped"
APRILTAG_ROS2_ARRAY = "apriltag_msgs/msg/AprilTagDetectionArray"
FIDUCIAL_ARRAY = "fiducial_msgs/msg/FiducialArray"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"

#: The pixel-corner types lislam reads: type -> what it holds (for ``lislam inspect``).
PIXEL_TYPES: dict[str, str] = {
    TAGSLAM_ARRAY: "AprilTag pixel corners (ROS 1 apriltag_msgs): 3D by IPPE",
    APRILTAG_ROS2_ARRAY: "AprilTag pixel corners (ROS 2 apriltag_ros): 3D by IPPE",
    FIDUCIAL_ARRAY: "ArUco pixel vertices (fiducial_msgs): 3D by IPPE",
}
DROP_REASONS = ("too small", "not a square", "too oblique")


@dataclass(frozen=True)
class TagSizes:
    """Tag sides [m]: by id first, then by family, then ``default`` (``None``: none)."""

    by_id: Mapping[int, float] = field(default_factory=dict)
    by_family: Mapping[str, float] = field(default_factory=dict)
    default: float | None = None

    @property
    def configured(self) -> bool:
        return bool(self.by_id or self.by_family or self.default is not None)

    def size(self, tag_id: int, family: str) -> float:
        """The side of tag ``tag_id`` of ``family``; ConfigError when none is configured."""
        if tag_id in self.by_id:
            return self.by_id[tag_id]
        if family and family in self.by_family:
            return self.by_family[family]
        if self.default is not None:
            return self.default
        fam = f" (family {family!r})" if family else ""
        raise ConfigError(
            f"tag {tag_id}{fam} has no size: set config detections.tag_size "
            "(a side in metres, or a mapping of ids, families and 'default' to sides)"
        )


@dataclass(frozen=True)
class CornerRules:
    """How corners become positions: sizes, the pixel noise and the drop thresholds."""

    sizes: TagSizes = field(default_factory=TagSizes)
    pixel_noise: float = 0.5  # [px] corner noise, standard deviation per axis
    min_side: float = 10.0  # [px] shortest image side of a usable tag
    max_reprojection: float = 2.0  # [px] RMS reprojection error of a usable tag
    max_tilt: float = 75.0  # [deg] tag normal vs. line of sight


@dataclass(frozen=True)
class PixelTags:
    """The tags of one image: ids, families, corners ``(m, 4, 2)`` [px], homographies."""

    stamp_ns: int
    frame_id: str
    ids: NDArray[np.int64]
    families: tuple[str, ...]
    corners: Array
    homographies: Array | None = None  # (m, 3, 3) where the message has them


def _xy(points: Any) -> list[tuple[float, float]]:
    if len(points) == 8 and not hasattr(points[0], "x"):  # apriltag_msgs 1.x: float64[8]
        flat = [float(c) for c in points]
        return [(flat[2 * k], flat[2 * k + 1]) for k in range(4)]
    return [(float(p.x), float(p.y)) for p in points]


def pixel_tags_from_msg(msgtype: str, msg: Any) -> PixelTags:
    """The pixel tags of a message of one of :data:`PIXEL_TYPES` (LogError: malformed)."""
    stamp = stamp_to_ns(msg.header.stamp)
    frame = normalize_frame(msg.header.frame_id)
    ids: list[int] = []
    fams: list[str] = []
    corners: list[list[tuple[float, float]]] = []
    homs: list[list[float]] = []
    if msgtype == FIDUCIAL_ARRAY:
        for f in msg.fiducials:
            ids.append(int(f.fiducial_id))
            fams.append("")
            xy = [(float(getattr(f, f"x{k}")), float(getattr(f, f"y{k}"))) for k in range(4)]
            corners.append(xy)
    else:
        items = msg.apriltags if msgtype == TAGSLAM_ARRAY else msg.detections
        for t in items:
            ids.append(int(t.id))
            fams.append(str(t.family))
            corners.append(_xy(t.corners))
            if hasattr(t, "homography"):
                homs.append([float(c) for c in t.homography])
    at = format_stamp(stamp)
    if any(len(c) != 4 for c in corners):
        raise LogError(f"at {at}: a tag has not four corners")
    pix = np.array(corners, dtype=np.float64).reshape(-1, 4, 2)
    if not np.all(np.isfinite(pix)):
        raise LogError(f"at {at}: tag corners are not finite")
    hom = np.array(homs, dtype=np.float64).reshape(-1, 3, 3) if homs else None
    return PixelTags(stamp, frame, np.array(ids, dtype=np.int64), tuple(fams), pix, hom)


def camera_from_msg(msg: Any) -> PinholeCamera:
    """The intrinsics of a ``sensor_msgs/CameraInfo`` (ROS 1 or ROS 2 field names)."""
    k = getattr(msg, "k", None)
    k = getattr(msg, "K", None) if k is None else k
    d = getattr(msg, "d", None)
    d = getattr(msg, "D", None) if d is None else d
    if k is None or d is None:
        raise LogError("a CameraInfo message without K or D")
    try:
        return PinholeCamera.of(
            list(k), str(msg.distortion_model), list(d), normalize_frame(msg.header.frame_id)
        )
    except ConfigError as err:
        raise LogError(f"CameraInfo of frame '{msg.header.frame_id}': {err}") from err


def corner_covariance(positions: Array, focal: float, sizes: Array, sigma: float) -> Array:
    """``(m, 3, 3)``: ``(sigma d / (2 f))^2`` across the line of sight and
    ``(sigma d^2 / (f s))^2`` along it, for camera-frame positions ``(m, 3)``."""
    d = np.sqrt(positions[:, 0] ** 2 + positions[:, 1] ** 2 + positions[:, 2] ** 2)
    n = positions / d[:, None]
    across = (0.5 * sigma * d / focal) ** 2
    along = (sigma * d * d / (focal * sizes)) ** 2
    nn = n[:, :, None] * n[:, None, :]
    return np.asarray(across[:, None, None] * (np.eye(3) - nn) + along[:, None, None] * nn)


def frame_from_corners(
    tags: PixelTags, camera: PinholeCamera, rules: CornerRules
) -> tuple[LandmarkFrame, dict[str, int]]:
    """The landmark frame (positions, covariances in the camera frame) of pixel tags and
    the number dropped per reason (:data:`DROP_REASONS`). ConfigError: a tag without size;
    LogError: an id twice."""
    m = len(tags.ids)
    unique, counts = np.unique(tags.ids, return_counts=True)
    if np.any(counts > 1):
        at = format_stamp(tags.stamp_ns)
        raise LogError(f"at {at}: tag id {int(unique[counts > 1][0])} appears twice")
    pairs = zip(tags.ids.tolist(), tags.families, strict=True)
    sizes = np.array([rules.sizes.size(int(i), f) for i, f in pairs], dtype=np.float64)
    drops = dict.fromkeys(DROP_REASONS, 0)
    if m == 0:
        nothing = np.zeros((0, 3)), tags.frame_id, np.zeros((0, 3, 3))
        return LandmarkFrame(tags.stamp_ns, tags.ids, *nothing), drops
    with np.errstate(all="ignore"):
        poses = square_poses(camera, tags.corners, sizes)
    small = ~(poses.side >= rules.min_side)
    bad = ~small & ~(poses.reprojection <= rules.max_reprojection)
    oblique = ~small & ~bad & ~(poses.tilt <= math.radians(rules.max_tilt))
    drops["too small"], drops["not a square"] = int(small.sum()), int(bad.sum())
    drops["too oblique"] = int(oblique.sum())
    keep = ~(small | bad | oblique) & np.all(np.isfinite(poses.translation), axis=1)
    t = poses.translation[keep]
    cov = corner_covariance(t, camera.focal, sizes[keep], rules.pixel_noise)
    return LandmarkFrame(tags.stamp_ns, tags.ids[keep], t, tags.frame_id, cov), drops


# -- writing (the simulator) --------------------------------------------------------------


def _tag_rotation(tag_id: int) -> Array:
    """A tag facing the camera (its z towards it), tilted about the camera's x and y axes
    by up to 26 degrees each, fixed per id (``math`` and ``exact``: the same bits on every
    CPU)."""
    a, b = 0.45 * math.sin(1.7 * tag_id), 0.45 * math.cos(2.3 * tag_id)
    ca, sa, cb, sb = math.cos(a), math.sin(a), math.cos(b), math.sin(b)
    rx = np.array([[1.0, 0.0, 0.0], [0.0, ca, -sa], [0.0, sa, ca]])
    ry = np.array([[cb, 0.0, sb], [0.0, 1.0, 0.0], [-sb, 0.0, cb]])
    return exact.matmul(exact.matmul(rx, ry), np.diag([1.0, -1.0, -1.0]))


def corners_msg(
    frame: LandmarkFrame,
    camera: PinholeCamera,
    size: float,
    resolution: tuple[int, int],
    noise_px: float,
    rng: np.random.Generator,
    ros_version: int,
) -> tuple[str, dict[str, Any]]:
    """``(type, mapping)`` of the tags at ``frame``'s camera-frame positions seen as pixel
    corners with Gaussian noise ``noise_px``; tags with a corner outside the image are
    not detected. ROS 1: tagslam's ``ApriltagArrayStamped``, ROS 2: ``apriltag_ros``'s."""
    sec, nanosec = divmod(frame.stamp_ns, 1_000_000_000)
    header = {"stamp": {"sec": sec, "nanosec": nanosec}, "frame_id": frame.frame_id}
    model = square_corners(size)[0]
    width, height = resolution
    items: list[dict[str, Any]] = []
    for i, p in zip(frame.ids.tolist(), frame.positions, strict=True):
        R = _tag_rotation(int(i))
        P = exact.matmul(model, R.T) + p  # the written values: CPU-independent sums
        if np.any(P[:, 2] <= 0.05):
            continue
        uv = camera.project(P) + noise_px * rng.standard_normal((4, 2))
        if np.any(uv < 0.0) or np.any(uv[:, 0] > width) or np.any(uv[:, 1] > height):
            continue
        centre = uv.mean(axis=0)
        if ros_version == 1:
            items.append(
                {
                    "id": int(i),
                    "family": "36h11",
                    "hamming": 0,
                    "border": 2,
                    "bits": 6,
                    "center": {"x": float(centre[0]), "y": float(centre[1]), "z": 0.0},
                    "corners": [{"x": float(u), "y": float(v), "z": 0.0} for u, v in uv],
                }
            )
        else:
            items.append(
                {
                    "family": "36h11",
                    "id": int(i),
                    "hamming": 0,
                    "goodness": 0.0,
                    "decision_margin": 50.0,
                    "centre": {"x": float(centre[0]), "y": float(centre[1])},
                    "corners": [{"x": float(u), "y": float(v)} for u, v in uv],
                    "homography": [0.0] * 9,
                }
            )
    if ros_version == 1:
        return TAGSLAM_ARRAY, {"header": header, "apriltags": items}
    return APRILTAG_ROS2_ARRAY, {"header": header, "detections": items}


def camera_info_msg(
    camera: PinholeCamera, resolution: tuple[int, int], stamp_ns: int, ros_version: int
) -> dict[str, Any]:
    """A ``sensor_msgs/CameraInfo`` mapping of the camera (ROS 1's or ROS 2's names)."""
    sec, nanosec = divmod(stamp_ns, 1_000_000_000)
    k = [camera.fx, 0.0, camera.cx, 0.0, camera.fy, camera.cy, 0.0, 0.0, 1.0]
    r = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
    p = [camera.fx, 0.0, camera.cx, 0.0, 0.0, camera.fy, camera.cy, 0.0, 0.0, 0.0, 1.0, 0.0]
    roi = {"x_offset": 0, "y_offset": 0, "height": 0, "width": 0, "do_rectify": False}
    names = ("D", "K", "R", "P") if ros_version == 1 else ("d", "k", "r", "p")
    header = {"stamp": {"sec": sec, "nanosec": nanosec}, "frame_id": camera.frame_id}
    return {
        "header": header,
        "height": resolution[1],
        "width": resolution[0],
        "distortion_model": "plumb_bob",
        names[0]: list(camera.distortion),
        names[1]: k,
        names[2]: r,
        names[3]: p,
        "binning_x": 0,
        "binning_y": 0,
        "roi": roi,
    }
