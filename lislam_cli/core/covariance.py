"""A right-invariant robot covariance as ``nav_msgs/Odometry``'s pose and twist covariances.

The filter basis (``inekf/filter.py``; any estimator with the same error) is the robot
block ``e = (xi_R, xi_v, xi_x, zeta_g, zeta_a)`` of the right-invariant error
``X = exp(xi) X^`` on ``SE_2(3)``: to first order ``R = exp(xi_R) R^``,
``v = v^ + xi_R x v^ + xi_v``, ``x = x^ + xi_R x x^ + xi_x``, and ``zeta = b - b^``.

``nav_msgs/Odometry`` (its message comments, REP-103) wants the pose's covariance in the
header's frame (the map), order ``(x, y, z, rotX, rotY, rotZ)``, the rotations about the
fixed axes of that frame, and the twist's in ``child_frame_id`` (the body). So, with
``dp = x - x^`` and ``dth`` from ``R = exp(dth) R^``,

    dp = xi_x - x^ x xi_R,          dth = xi_R,

and for the body velocity ``R^T v`` and the bias-corrected rate ``w^ = gyro - b^_g`` (the
true rate is ``gyro - b_g - n_g``),

    d(R^T v) = R^T xi_v,            dw = -zeta_g - n_g,

each to first order. The gyro's white noise ``n_g`` of one held sample has the variance
``sigma_g^2 / dt`` per axis (a density ``sigma_g`` [rad/s/sqrt(Hz)] over the sample period).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from lislam_cli.errors import ObserverError

__all__ = ["ROBOT_ROWS", "odometry_covariances"]

Array = NDArray[np.float64]

ROBOT_ROWS = 15  # xi_R 0:3, xi_v 3:6, xi_x 6:9, zeta_g 9:12, zeta_a 12:15


def _hat(x: Array) -> Array:
    """``x^`` for ``(k, 3)`` vectors: ``(k, 3, 3)``."""
    out = np.zeros((*x.shape[:-1], 3, 3))
    out[..., 0, 1], out[..., 0, 2] = -x[..., 2], x[..., 1]
    out[..., 1, 0], out[..., 1, 2] = x[..., 2], -x[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -x[..., 1], x[..., 0]
    return out


def _t(M: Array) -> Array:
    return np.swapaxes(M, -1, -2)


def odometry_covariances(
    R: Array, x: Array, P: Array, gyro_noise_variance: Array | float = 0.0
) -> tuple[Array, Array]:
    """The pose and twist covariances ``(k, 6, 6)`` of ``k`` estimates.

    ``R`` ``(k, 3, 3)`` and ``x`` ``(k, 3)`` the estimate (world frame), ``P`` ``(k, n, n)``
    with ``n >= 15`` the covariance in the filter basis (module docstring; rows past 15,
    e.g. landmarks, are ignored), ``gyro_noise_variance`` the variance [rad^2/s^2] per
    axis of one gyro sample's white noise, scalar or ``(k,)``. The twist is the body
    velocity and the bias-corrected gyro rate.
    """
    R = np.asarray(R, dtype=np.float64).reshape(-1, 3, 3)
    k = len(R)
    x = np.asarray(x, dtype=np.float64).reshape(k, 3)
    P = np.asarray(P, dtype=np.float64)
    if P.ndim != 3 or len(P) != k or P.shape[1] < ROBOT_ROWS or P.shape[1] != P.shape[2]:
        msg = f"covariance of shape {P.shape}, expected ({k}, n, n) with n >= {ROBOT_ROWS}"
        raise ObserverError(msg)
    Pr = P[:, :ROBOT_ROWS, :ROBOT_ROWS]

    def blk(i: int, j: int) -> Array:
        out: Array = Pr[:, 3 * i : 3 * i + 3, 3 * j : 3 * j + 3]
        return out

    X = _hat(x)
    P_RR, P_xR, P_xx = blk(0, 0), blk(2, 0), blk(2, 2)
    pose = np.empty((k, 6, 6))
    pos_rot = P_xR - X @ P_RR  # cov(dp, dth)
    pose[:, 0:3, 0:3] = P_xx - P_xR @ _t(X) - X @ _t(P_xR) + X @ P_RR @ _t(X)
    pose[:, 0:3, 3:6] = pos_rot
    pose[:, 3:6, 0:3] = _t(pos_rot)
    pose[:, 3:6, 3:6] = P_RR
    Rt = _t(R)
    twist = np.empty((k, 6, 6))
    lin_ang = -(Rt @ blk(1, 3))  # cov(R^T xi_v, -zeta_g)
    twist[:, 0:3, 0:3] = Rt @ blk(1, 1) @ R
    twist[:, 0:3, 3:6] = lin_ang
    twist[:, 3:6, 0:3] = _t(lin_ang)
    noise = np.broadcast_to(np.asarray(gyro_noise_variance, dtype=np.float64), (k,))
    twist[:, 3:6, 3:6] = blk(3, 3) + noise[:, None, None] * np.eye(3)
    return 0.5 * (pose + _t(pose)), 0.5 * (twist + _t(twist))
