"""The pose of a square tag from its four image corners: IPPE (Collins & Bartoli 2014).

T. Collins and A. Bartoli, *Infinitesimal Plane-Based Pose Estimation*, IJCV 109 (2014).
The tag's corners in its own frame are ``(-h, -h), (h, -h), (h, h), (-h, h)`` (``h`` half
the side; counter-clockwise from the bottom left, AprilTag's order), the image corners
undistorted to normalised coordinates (``core.camera``). Steps, for each tag at once:

1. the homography from the unit square to the corners, in closed form (Heckbert's
   square-to-quadrilateral map), gives the image ``v`` of the tag's centre and the
   Jacobian ``J`` of the plane-to-image map there (per metre of the tag plane);
2. with ``R_v`` the rotation taking ``e_z`` to the ray through ``v`` and
   ``B = [I | -v] R_v[:, :2]``, ``A = B^-1 J = W / z`` where ``z`` is the centre's depth
   and ``W`` the top 2x2 block of ``R_v^T R[:, :2]`` — whose largest singular value is 1:
   ``z = 1 / sigma_max(A)``; completing ``W``'s columns to unit vectors gives two rotations
   (the third row's sign: IPPE's two-fold ambiguity);
3. for each rotation the translation is the linear least-squares fit of all four corners;
   the solution with the smaller reprojection error (RMS, pixels, through the distortion)
   wins; the other's error over it is the *ambiguity ratio*.

A corner list wound the other way (clockwise) gives the tag seen from behind: the same
centre, the orientation flipped — lislam uses the centre only. Everything is closed-form
elementwise arithmetic (no LAPACK): the result does not depend on the CPU.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from lislam_cli.core.camera import PinholeCamera

__all__ = ["SquarePoses", "square_corners", "square_poses"]

Array = NDArray[np.float64]

_UNIT = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])


def square_corners(size: float | Array) -> Array:
    """The corners of squares of side ``size`` in their own frame, ``(m, 4, 3)`` (z = 0)."""
    s = np.atleast_1d(np.asarray(size, dtype=np.float64))
    xy = (_UNIT - 0.5)[None, :, :] * s[:, None, None]
    return np.concatenate([xy, np.zeros((len(s), 4, 1))], axis=2)


@dataclass(frozen=True)
class SquarePoses:
    """The poses of ``m`` square tags in the camera frame, and how well they are fixed."""

    rotation: Array  # (m, 3, 3) the tag's axes in the camera frame
    translation: Array  # (m, 3) the tag's centre in the camera frame [m]
    reprojection: Array  # (m,) RMS reprojection error of the chosen solution [px]
    ambiguity: Array  # (m,) the other solution's RMS error over the chosen one's (>= 1)
    tilt: Array  # (m,) angle between the tag's normal and the line of sight [rad]
    side: Array  # (m,) the shortest side of the corner quadrilateral [px]


def _homography(q: Array) -> tuple[Array, Array]:
    """The centre image ``v`` (m, 2) and the Jacobian (m, 2, 2) per unit square side of
    the map from the unit square onto the quadrilaterals ``q`` (m, 4, 2)."""
    x0, x1, x2, x3 = (q[:, k, 0] for k in range(4))
    y0, y1, y2, y3 = (q[:, k, 1] for k in range(4))
    sx, sy = x0 - x1 + x2 - x3, y0 - y1 + y2 - y3
    dx1, dx2, dy1, dy2 = x1 - x2, x3 - x2, y1 - y2, y3 - y2
    den = dx1 * dy2 - dx2 * dy1
    g = (sx * dy2 - dx2 * sy) / den
    h = (dx1 * sy - sx * dy1) / den
    a, b, c = x1 - x0 + g * x1, x3 - x0 + h * x3, x0
    d, e, f = y1 - y0 + g * y1, y3 - y0 + h * y3, y0
    # at the centre (u, w) = (1/2, 1/2): x = N_x / D, y = N_y / D
    nx, ny, dd = 0.5 * (a + b) + c, 0.5 * (d + e) + f, 0.5 * (g + h) + 1.0
    vx, vy = nx / dd, ny / dd
    jac = np.empty((len(q), 2, 2))
    jac[:, 0, 0] = (a - vx * g) / dd
    jac[:, 0, 1] = (b - vx * h) / dd
    jac[:, 1, 0] = (d - vy * g) / dd
    jac[:, 1, 1] = (e - vy * h) / dd
    return np.stack([vx, vy], axis=1), jac


def _ray_rotation(v: Array) -> Array:
    """``R_v`` (m, 3, 3): the rotation taking ``e_z`` to the unit ray through ``(v, 1)``."""
    n = np.sqrt(v[:, 0] ** 2 + v[:, 1] ** 2 + 1.0)
    a, b, c = v[:, 0] / n, v[:, 1] / n, 1.0 / n
    k = 1.0 / (1.0 + c)  # w = e_z x t = (-b, a, 0); R = I + [w]x + [w]x^2 / (1 + c)
    R = np.empty((len(v), 3, 3))
    R[:, 0, 0] = 1.0 - k * a * a
    R[:, 0, 1] = -k * a * b
    R[:, 0, 2] = a
    R[:, 1, 0] = -k * a * b
    R[:, 1, 1] = 1.0 - k * b * b
    R[:, 1, 2] = b
    R[:, 2, 0] = -a
    R[:, 2, 1] = -b
    R[:, 2, 2] = c
    return R


def _rotations(v: Array, J: Array) -> tuple[Array, Array]:
    """IPPE's two rotations (m, 3, 3) from the centre image and the Jacobian [per m]."""
    Rv = _ray_rotation(v)
    b00 = Rv[:, 0, 0] - v[:, 0] * Rv[:, 2, 0]
    b01 = Rv[:, 0, 1] - v[:, 0] * Rv[:, 2, 1]
    b10 = Rv[:, 1, 0] - v[:, 1] * Rv[:, 2, 0]
    b11 = Rv[:, 1, 1] - v[:, 1] * Rv[:, 2, 1]
    det = b00 * b11 - b01 * b10
    i00, i01, i10, i11 = b11 / det, -b01 / det, -b10 / det, b00 / det
    a00 = i00 * J[:, 0, 0] + i01 * J[:, 1, 0]
    a01 = i00 * J[:, 0, 1] + i01 * J[:, 1, 1]
    a10 = i10 * J[:, 0, 0] + i11 * J[:, 1, 0]
    a11 = i10 * J[:, 0, 1] + i11 * J[:, 1, 1]
    p, q, r = a00 * a00 + a10 * a10, a00 * a01 + a10 * a11, a01 * a01 + a11 * a11
    gamma = np.sqrt(0.5 * (p + r + np.sqrt((p - r) ** 2 + 4.0 * q * q)))
    w00, w01, w10, w11 = a00 / gamma, a01 / gamma, a10 / gamma, a11 / gamma
    c0 = np.sqrt(np.maximum(0.0, 1.0 - w00 * w00 - w10 * w10))
    c1 = np.sqrt(np.maximum(0.0, 1.0 - w01 * w01 - w11 * w11))
    c1 = np.where(w00 * w01 + w10 * w11 > 0.0, -c1, c1)
    out = []
    for sign in (1.0, -1.0):
        col0 = np.stack([w00, w10, sign * c0], axis=1)
        col1 = np.stack([w01, w11, sign * c1], axis=1)
        W = np.stack([col0, col1, np.cross(col0, col1)], axis=2)
        out.append(_matmul(Rv, W))
    return out[0], out[1]


def _matmul(A: Array, B: Array) -> Array:
    """``A[i] @ B[i]`` for (m, 3, 3) stacks, summed in index order (no BLAS, no SIMD sums)."""
    return (
        A[:, :, 0, None] * B[:, None, 0, :]
        + A[:, :, 1, None] * B[:, None, 1, :]
        + (A[:, :, 2, None] * B[:, None, 2, :])
    )


def _rotate(R: Array, X: Array) -> Array:
    """``R[i] @ X[i, k]`` for rotations (m, 3, 3) and points (m, k, 3)."""
    return (
        R[:, None, :, 0] * X[:, :, 0, None]
        + R[:, None, :, 1] * X[:, :, 1, None]
        + (R[:, None, :, 2] * X[:, :, 2, None])
    )


def _sum4(a: Array) -> Array:
    """The sum over the four corners (axis 1), in order."""
    return a[:, 0] + a[:, 1] + a[:, 2] + a[:, 3]


def _solve3(M: Array, r: Array) -> Array:
    """``M^-1 r`` for (m, 3, 3) and (m, 3), by cofactors (no LAPACK)."""
    c = np.empty_like(M)
    for i in range(3):
        for j in range(3):
            i1, i2, j1, j2 = (i + 1) % 3, (i + 2) % 3, (j + 1) % 3, (j + 2) % 3
            c[:, j, i] = M[:, i1, j1] * M[:, i2, j2] - M[:, i1, j2] * M[:, i2, j1]
    det = M[:, 0, 0] * c[:, 0, 0] + M[:, 0, 1] * c[:, 1, 0] + M[:, 0, 2] * c[:, 2, 0]
    x = c[:, :, 0] * r[:, 0, None] + c[:, :, 1] * r[:, 1, None] + c[:, :, 2] * r[:, 2, None]
    return x / det[:, None]


def _translation(R: Array, model: Array, xy: Array) -> Array:
    """The least-squares translation (m, 3) given the rotations: for every corner,
    ``[I | -u] (R X + t) = 0``."""
    P = _rotate(R, model)  # (m, 4, 3) rotated corners
    u, w = xy[:, :, 0], xy[:, :, 1]
    # rows (1, 0, -u) and (0, 1, -w); right sides u P_z - P_x and w P_z - P_y
    ru, rw = u * P[:, :, 2] - P[:, :, 0], w * P[:, :, 2] - P[:, :, 1]
    M = np.zeros((len(R), 3, 3))
    M[:, 0, 0] = 4.0
    M[:, 1, 1] = 4.0
    M[:, 0, 2] = M[:, 2, 0] = -_sum4(u)
    M[:, 1, 2] = M[:, 2, 1] = -_sum4(w)
    M[:, 2, 2] = _sum4(u * u + w * w)
    rhs = np.stack([_sum4(ru), _sum4(rw), -_sum4(u * ru + w * rw)], axis=1)
    return _solve3(M, rhs)


def _rms(camera: PinholeCamera, R: Array, t: Array, model: Array, pixels: Array) -> Array:
    P = _rotate(R, model) + t[:, None, :]
    ok = np.all(P[:, :, 2] > 0.0, axis=1)
    uv = camera.project(P.reshape(-1, 3)).reshape(-1, 4, 2)
    d = uv - pixels
    err = np.sqrt(0.25 * _sum4(d[:, :, 0] ** 2 + d[:, :, 1] ** 2))
    return np.where(ok, err, np.inf)


def square_poses(camera: PinholeCamera, pixels: Array, sizes: Array) -> SquarePoses:
    """The poses of square tags of side ``sizes`` (m,) [m] from their image corners
    ``pixels`` (m, 4, 2) (raw pixels: the camera's distortion is removed here)."""
    px = np.asarray(pixels, dtype=np.float64).reshape(-1, 4, 2)
    s = np.asarray(sizes, dtype=np.float64).reshape(-1)
    m = len(px)
    xy = camera.undistort(px.reshape(-1, 2)).reshape(m, 4, 2)
    v, J = _homography(xy)
    J = J / s[:, None, None]
    model = square_corners(s)
    R1, R2 = _rotations(v, J)
    t1, t2 = _translation(R1, model, xy), _translation(R2, model, xy)
    e1, e2 = _rms(camera, R1, t1, model, px), _rms(camera, R2, t2, model, px)
    first = e1 <= e2
    R = np.where(first[:, None, None], R1, R2)
    t = np.where(first[:, None], t1, t2)
    best, other = np.minimum(e1, e2), np.maximum(e1, e2)
    with np.errstate(divide="ignore", invalid="ignore"):
        ambiguity = np.where(best > 0.0, other / best, np.inf)
    dist = np.sqrt(t[:, 0] ** 2 + t[:, 1] ** 2 + t[:, 2] ** 2)
    normal = R[:, :, 2]
    cos_tilt = np.abs(normal[:, 0] * t[:, 0] + normal[:, 1] * t[:, 1] + normal[:, 2] * t[:, 2])
    cos_tilt = cos_tilt / dist
    tilt = np.arccos(np.clip(cos_tilt, 0.0, 1.0))
    edge = px - np.roll(px, -1, axis=1)
    sides = np.sqrt(edge[:, :, 0] ** 2 + edge[:, :, 1] ** 2).min(axis=1)
    return SquarePoses(R, t, best, ambiguity, tilt, sides)
