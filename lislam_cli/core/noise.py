"""The range-dependent detection noise: ``sigma0 (1 + (d / d0)^2)`` per axis at range ``d``.

One source for the simulator (``sim.devset``'s ``noise_range``) and for ``lislam run``
(config ``detections.noise``): a fiducial's position error grows with the square of its
distance (pixel noise over focal length, times ``d^2`` over the tag size).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ["RangeNoise", "range_sigma"]

Array = NDArray[np.float64]


def range_sigma(sigma0: float, d0: float | None, d: Array) -> Array:
    """``sigma0 (1 + (d / d0)^2)`` [m] per axis at ranges ``d`` (``d0`` None: ``sigma0``)."""
    return np.asarray(sigma0 * (np.ones_like(d) if d0 is None else 1.0 + (d / d0) ** 2))


@dataclass(frozen=True)
class RangeNoise:
    """The model ``sigma0 (1 + (d / d0)^2)``: ``sigma0`` [m] at zero range, ``d0`` [m]."""

    sigma0: float
    d0: float | None = None

    def covariances(self, positions: Array) -> Array:
        """Isotropic covariances ``(m, 3, 3)`` of detections at ``positions`` ``(m, 3)``
        (the range is measured from the sensor: the positions' frame origin)."""
        p = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
        d = np.sqrt(p[:, 0] ** 2 + p[:, 1] ** 2 + p[:, 2] ** 2)
        s2 = range_sigma(self.sigma0, self.d0, d) ** 2
        return np.asarray(s2[:, None, None] * np.eye(3))
