"""IPPE: square tags' poses from their corners, exact without noise, and their noise."""

from __future__ import annotations

import numpy as np

from lislam_cli.core import so3
from lislam_cli.core.camera import PinholeCamera
from lislam_cli.core.ippe import square_corners, square_poses

CAMERA = PinholeCamera(458.0, 457.0, 367.0, 248.0, (-0.28, 0.07, 0.0002, 0.00002, 0.0))
FACING = np.diag([1.0, -1.0, -1.0])  # the tag's z towards the camera


def _tags(m: int, seed: int, max_tilt: float = 0.6) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    R = np.stack([so3.exp(rng.uniform(-max_tilt, max_tilt, 3)) @ FACING for _ in range(m)])
    t = np.c_[rng.uniform(-0.8, 0.8, m), rng.uniform(-0.5, 0.5, m), rng.uniform(1.0, 5.0, m)]
    s = rng.uniform(0.1, 0.3, m)
    return R, t, s


def _pixels(R: np.ndarray, t: np.ndarray, s: np.ndarray) -> np.ndarray:
    P = np.einsum("mij,mkj->mki", R, square_corners(s)) + t[:, None, :]
    return CAMERA.project(P.reshape(-1, 3)).reshape(-1, 4, 2)


def test_exact_corners_give_the_exact_pose() -> None:
    R, t, s = _tags(300, 1)
    poses = square_poses(CAMERA, _pixels(R, t, s), s)
    assert np.abs(poses.translation - t).max() < 1e-11
    assert np.abs(poses.rotation - R).max() < 1e-10
    assert poses.reprojection.max() < 1e-9
    assert np.all(poses.ambiguity > 1.0)
    cos = np.abs(np.einsum("mi,mi->m", R[:, :, 2], t)) / np.linalg.norm(t, axis=1)
    np.testing.assert_allclose(poses.tilt, np.arccos(np.clip(cos, 0, 1)), atol=1e-9)


def test_the_other_winding_gives_the_same_centre() -> None:
    R, t, s = _tags(50, 2)
    px = _pixels(R, t, s)[:, ::-1, :]  # clockwise: the tag seen from behind
    poses = square_poses(CAMERA, px, s)
    assert np.abs(poses.translation - t).max() < 1e-11
    assert poses.reprojection.max() < 1e-9


def test_pixel_noise_gives_the_range_squared_error_model() -> None:
    """Along the line of sight the error is about sigma d^2 / (f s), across sigma d / (2 f)
    (``msgs.pixel_tags.corner_covariance``); measured RMS ratios 0.99 and 1.07."""
    R, t, s = _tags(400, 3, max_tilt=0.5)
    rng = np.random.default_rng(4)
    sigma, f = 0.5, CAMERA.focal
    px = _pixels(R, t, s)
    d = np.linalg.norm(t, axis=1)
    n = t / d[:, None]
    along, across = [], []
    for _ in range(10):
        e = square_poses(CAMERA, px + sigma * rng.standard_normal(px.shape), s).translation - t
        a = np.einsum("mi,mi->m", e, n)
        along.append(a / (sigma * d**2 / (f * s)))
        across.append(
            np.linalg.norm(e - a[:, None] * n, axis=1) / np.sqrt(2) / (0.5 * sigma * d / f)
        )
    rms_along = float(np.sqrt(np.mean(np.square(along))))
    rms_across = float(np.sqrt(np.mean(np.square(across))))
    assert 0.4 < rms_along < 1.5, rms_along
    assert 0.6 < rms_across < 1.5, rms_across
