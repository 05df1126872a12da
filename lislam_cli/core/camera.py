"""A pinhole camera with ``plumb_bob`` distortion: projection, and its iterative inverse.

``plumb_bob`` is ROS's (and OpenCV's) radial-tangential model: for normalised coordinates
``(x, y)`` and ``r^2 = x^2 + y^2``, the distorted point is
``x (1 + k1 r^2 + k2 r^4 + k3 r^6) + 2 p1 x y + p2 (r^2 + 2 x^2)`` and
``y (1 + ...) + p1 (r^2 + 2 y^2) + 2 p2 x y``, the pixel ``(fx x_d + cx, fy y_d + cy)``
(``sensor_msgs/CameraInfo``: ``D = [k1, k2, p1, p2, k3]``, ``K`` row-major). Removing the
distortion has no closed form; :meth:`PinholeCamera.undistort` iterates the fixed point
``x = (x_d - tangential(x)) / radial(x)`` (as OpenCV's ``undistortPoints``) until it
moves less than ``1e-15``, at most ``UNDISTORT_ITERATIONS`` times.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from lislam_cli.errors import ConfigError

__all__ = ["DISTORTION_MODELS", "UNDISTORT_ITERATIONS", "PinholeCamera"]

Array = NDArray[np.float64]

#: The distortion models lislam removes ('' and ``none``: no distortion).
DISTORTION_MODELS = ("plumb_bob", "none", "")
UNDISTORT_ITERATIONS = 100


@dataclass(frozen=True)
class PinholeCamera:
    """Intrinsics ``fx, fy, cx, cy`` [px] and ``plumb_bob`` coefficients (k1 k2 p1 p2 k3)."""

    fx: float
    fy: float
    cx: float
    cy: float
    distortion: tuple[float, float, float, float, float] = (0.0, 0.0, 0.0, 0.0, 0.0)
    frame_id: str = ""

    @staticmethod
    def of(
        k: list[float] | tuple[float, ...] | Array,
        model: str,
        d: list[float] | tuple[float, ...] | Array,
        frame_id: str = "",
    ) -> PinholeCamera:
        """From a CameraInfo's ``K`` (9, row-major), ``distortion_model`` and ``D``.

        ConfigError for a distortion model other than ``plumb_bob`` (or none), a ``D`` of
        more than five coefficients, or a non-positive or non-finite focal length.
        """
        kk = np.asarray(k, dtype=np.float64).reshape(-1)
        if kk.shape != (9,):
            raise ConfigError(f"camera matrix K must have 9 entries, got {kk.size}")
        dd = [float(c) for c in np.asarray(d, dtype=np.float64).reshape(-1)]
        if model not in DISTORTION_MODELS:
            raise ConfigError(
                f"distortion model {model!r} is not supported (plumb_bob or none; "
                "rectify the corners or give the intrinsics in config detections.camera)"
            )
        if model != "plumb_bob" and any(dd):
            raise ConfigError(f"distortion model {model!r} with coefficients {dd}")
        if len(dd) > 5:
            raise ConfigError(f"plumb_bob takes at most 5 coefficients, got {len(dd)}")
        dd += [0.0] * (5 - len(dd))
        fx, fy, cx, cy = float(kk[0]), float(kk[4]), float(kk[2]), float(kk[5])
        if not all(np.isfinite([fx, fy, cx, cy, *dd])) or fx <= 0.0 or fy <= 0.0:
            raise ConfigError(f"camera intrinsics fx={fx}, fy={fy}, cx={cx}, cy={cy} are unusable")
        return PinholeCamera(fx, fy, cx, cy, (dd[0], dd[1], dd[2], dd[3], dd[4]), frame_id)

    @property
    def focal(self) -> float:
        """The mean focal length [px] (for noise propagation)."""
        return 0.5 * (self.fx + self.fy)

    def distort(self, xy: Array) -> Array:
        """Distorted normalised coordinates of undistorted ones ``(n, 2)``."""
        k1, k2, p1, p2, k3 = self.distortion
        x, y = xy[:, 0], xy[:, 1]
        r2 = x * x + y * y
        radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
        yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
        return np.stack([xd, yd], axis=1)

    def project(self, points: Array) -> Array:
        """Pixels ``(n, 2)`` of camera-frame points ``(n, 3)`` (z > 0)."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        d = self.distort(p[:, :2] / p[:, 2:3])
        return np.stack([self.fx * d[:, 0] + self.cx, self.fy * d[:, 1] + self.cy], axis=1)

    def undistort(self, pixels: Array) -> Array:
        """Undistorted normalised coordinates ``(n, 2)`` of pixels ``(n, 2)``."""
        uv = np.asarray(pixels, dtype=np.float64).reshape(-1, 2)
        xd = np.stack([(uv[:, 0] - self.cx) / self.fx, (uv[:, 1] - self.cy) / self.fy], axis=1)
        if not any(self.distortion):
            return xd
        k1, k2, p1, p2, k3 = self.distortion
        xy = xd.copy()
        for _ in range(UNDISTORT_ITERATIONS):
            x, y = xy[:, 0], xy[:, 1]
            r2 = x * x + y * y
            radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
            tx = 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
            ty = p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
            new = np.stack([(xd[:, 0] - tx) / radial, (xd[:, 1] - ty) / radial], axis=1)
            step = float(np.abs(new - xy).max(initial=0.0))
            xy = new
            if step < 1e-15:
                break
        return xy
