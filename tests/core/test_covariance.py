"""The odometry covariances of a right-invariant robot covariance: an analytic case and a
Monte-Carlo check of the first-order map against errors drawn in the filter basis and
measured as ``nav_msgs/Odometry`` defines them."""

from __future__ import annotations

import numpy as np
import pytest

from lislam_cli.core import so3
from lislam_cli.core.covariance import odometry_covariances
from lislam_cli.errors import ObserverError


def _spd(rng: np.random.Generator, n: int, scale: float) -> np.ndarray:
    A = rng.normal(size=(n, n)) * scale
    out: np.ndarray = A @ A.T + np.eye(n) * scale**2
    return out


def _exp_and_gamma1(phi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rodrigues' ``exp`` and ``Gamma1`` (the left Jacobian) of many vectors."""
    theta = np.linalg.norm(phi, axis=1)[:, None, None]
    K = np.zeros((len(phi), 3, 3))
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -phi[:, 2], phi[:, 1], -phi[:, 0]
    K = K - np.swapaxes(K, 1, 2)
    K2, eye = K @ K, np.eye(3)
    exp = eye + np.sin(theta) / theta * K + (1 - np.cos(theta)) / theta**2 * K2
    J = eye + (1 - np.cos(theta)) / theta**2 * K + (theta - np.sin(theta)) / theta**3 * K2
    return exp, J


def _log(R: np.ndarray) -> np.ndarray:
    """The rotation vectors of many rotations (angles well below pi)."""
    w = np.stack([R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]], 1)
    s = 0.5 * np.linalg.norm(w, axis=1)
    c = 0.5 * (np.trace(R, axis1=1, axis2=2) - 1.0)
    theta = np.arctan2(s, c)
    out: np.ndarray = w * (0.5 * theta / s)[:, None]
    return out


def test_identity_at_the_origin_is_the_blocks_of_p() -> None:
    """At ``R = I``, ``x = 0`` the map is a reordering: position, attitude; velocity, -gyro bias."""
    P = _spd(np.random.default_rng(1), 18, 0.1)  # with one landmark, ignored
    pose, twist = odometry_covariances(np.eye(3)[None], np.zeros((1, 3)), P[None], 0.25)
    order = [6, 7, 8, 0, 1, 2]
    np.testing.assert_allclose(pose[0], P[np.ix_(order, order)], atol=1e-15)
    sign = np.array([1, 1, 1, -1, -1, -1.0])
    expected = P[np.ix_([3, 4, 5, 9, 10, 11], [3, 4, 5, 9, 10, 11])] * np.outer(sign, sign)
    expected[3:, 3:] += 0.25 * np.eye(3)
    np.testing.assert_allclose(twist[0], expected, atol=1e-15)


def test_pure_attitude_error_moves_the_position_by_x_cross() -> None:
    """An attitude error alone (``xi_x = 0``) moves the position by ``xi_R x x^``: a
    rotation error about z at ``x^ = (2, 0, 0)`` is a y error of twice its size."""
    P = np.zeros((15, 15))
    P[2, 2] = 1e-4  # xi_R about z
    pose, _ = odometry_covariances(np.eye(3)[None], np.array([[2.0, 0.0, 0.0]]), P[None])
    assert pose[0, 1, 1] == pytest.approx(4e-4)
    assert pose[0, 1, 5] == pytest.approx(2e-4)
    assert pose[0, 5, 5] == pytest.approx(1e-4)
    assert pose[0, 0, 0] == pose[0, 2, 2] == 0.0


def test_monte_carlo_matches_the_first_order_map() -> None:
    """Errors ``e ~ N(0, P)`` retracted exactly (``X = exp(xi) X^`` on SE_2(3)); the
    sample covariance of the pose error (``x - x^``, ``log(R R^T)`` in the map frame) and
    of the twist error (body velocity, ``-zeta_g`` plus the gyro noise) equals the map's
    to sampling accuracy."""
    rng = np.random.default_rng(5)
    R0 = so3.exp(np.array([0.3, -0.5, 1.1]))
    v0, x0 = np.array([1.0, -0.4, 0.2]), np.array([3.0, 1.5, -0.7])
    P = _spd(rng, 15, 3e-3)
    noise = 4e-6
    pose, twist = odometry_covariances(R0[None], x0[None], P[None], noise)
    n = 40_000
    e = rng.multivariate_normal(np.zeros(15), P, size=n)
    n_g = rng.normal(size=(n, 3)) * np.sqrt(noise)
    Q, J = _exp_and_gamma1(e[:, 0:3])
    R = Q @ R0
    v = Q @ v0 + np.einsum("nij,nj->ni", J, e[:, 3:6])
    x = Q @ x0 + np.einsum("nij,nj->ni", J, e[:, 6:9])
    dp, dth = x - x0, _log(R @ R0.T)
    dv = np.einsum("nji,nj->ni", R, v) - R0.T @ v0
    dw = -e[:, 9:12] - n_g  # true rate minus the corrected gyro
    for got, sample in ((pose[0], np.hstack([dp, dth])), (twist[0], np.hstack([dv, dw]))):
        emp = np.cov(sample.T)
        scale = np.sqrt(np.outer(np.diag(got), np.diag(got)))
        # 40,000 samples: a correlation's standard error is ~0.005; first-order terms ~1e-3
        np.testing.assert_array_less(np.abs(emp - got) / scale, 0.03)


def test_batched_and_symmetric() -> None:
    rng = np.random.default_rng(2)
    k = 5
    R = np.array([so3.exp(rng.normal(size=3)) for _ in range(k)])
    x = rng.normal(size=(k, 3))
    P = np.array([_spd(rng, 21, 0.05) for _ in range(k)])
    pose, twist = odometry_covariances(R, x, P, np.full(k, 1e-3))
    for j in range(k):
        one = odometry_covariances(R[j : j + 1], x[j : j + 1], P[j : j + 1], 1e-3)
        np.testing.assert_allclose(pose[j], one[0][0], rtol=1e-14)
        np.testing.assert_allclose(twist[j], one[1][0], rtol=1e-14)
    for c in (pose, twist):
        np.testing.assert_array_equal(c, np.swapaxes(c, 1, 2))
        assert (np.linalg.eigvalsh(c) > 0).all()


def test_bad_shape_is_an_error() -> None:
    with pytest.raises(ObserverError, match=r"expected \(1, n, n\) with n >= 15"):
        odometry_covariances(np.eye(3)[None], np.zeros((1, 3)), np.zeros((1, 9, 9)))
