"""The pinhole camera: projection and the iterative removal of plumb_bob distortion."""

from __future__ import annotations

import numpy as np
import pytest

from lislam_cli.core.camera import PinholeCamera
from lislam_cli.errors import ConfigError

# EuRoC's cam0 (radial-tangential = plumb_bob): a strong barrel distortion
EUROC = PinholeCamera(
    458.654, 457.296, 367.215, 248.375, (-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05, 0.0)
)


def test_undistort_inverts_distort_over_the_image() -> None:
    rng = np.random.default_rng(3)
    xy = rng.uniform([-0.8, -0.55], [0.8, 0.55], size=(500, 2))  # beyond EuRoC's corners
    pixels = EUROC.project(np.c_[xy, np.ones(len(xy))])
    assert np.abs(EUROC.undistort(pixels) - xy).max() < 1e-12


def test_projection_scales_with_depth_and_has_the_principal_point() -> None:
    cam = PinholeCamera(500.0, 400.0, 320.0, 240.0)
    uv = cam.project(np.array([[0.0, 0.0, 2.0], [1.0, -1.0, 4.0], [2.0, -2.0, 8.0]]))
    np.testing.assert_allclose(uv, [[320.0, 240.0], [445.0, 140.0], [445.0, 140.0]])
    np.testing.assert_allclose(cam.undistort(uv)[1], [0.25, -0.25])


def test_camera_info_matrices() -> None:
    k = [600.0, 0.0, 640.0, 0.0, 610.0, 512.0, 0.0, 0.0, 1.0]
    cam = PinholeCamera.of(k, "plumb_bob", [0.1, -0.01, 0.0, 0.0], "cam")
    assert (cam.fx, cam.fy, cam.cx, cam.cy, cam.frame_id) == (600.0, 610.0, 640.0, 512.0, "cam")
    assert cam.distortion == (0.1, -0.01, 0.0, 0.0, 0.0)
    assert cam.focal == 605.0
    assert PinholeCamera.of(k, "", []).distortion == (0.0,) * 5


@pytest.mark.parametrize(
    ("k", "model", "d", "needle"),
    [
        ([600.0, 0, 640, 0, 600, 512, 0, 0, 1], "equidistant", [0.1] * 4, "not supported"),
        ([600.0, 0, 640, 0, 600, 512, 0, 0, 1], "none", [0.1], "with coefficients"),
        ([600.0, 0, 640, 0, 600, 512, 0, 0, 1], "plumb_bob", [0.1] * 8, "at most 5"),
        ([0.0] * 9, "plumb_bob", [], "unusable"),
        ([1.0] * 4, "plumb_bob", [], "9 entries"),
    ],
)
def test_unusable_intrinsics_are_errors(
    k: list[float], model: str, d: list[float], needle: str
) -> None:
    with pytest.raises(ConfigError, match=needle):
        PinholeCamera.of(k, model, d)
