"""The range-dependent detection noise model (one source for the simulator and runs)."""

from __future__ import annotations

import numpy as np

from lislam_cli.core.noise import RangeNoise, range_sigma


def test_range_sigma_is_sigma0_one_plus_range_over_d0_squared() -> None:
    d = np.array([0.0, 5.0, 10.0])
    np.testing.assert_array_equal(range_sigma(0.01, 5.0, d), [0.01, 0.02, 0.05])
    np.testing.assert_array_equal(range_sigma(0.01, None, d), [0.01, 0.01, 0.01])


def test_covariances_are_isotropic_at_the_sensor_range() -> None:
    cov = RangeNoise(0.01, 5.0).covariances(np.array([[3.0, 0.0, 4.0], [0.0, 0.0, 0.0]]))
    np.testing.assert_allclose(cov[0], 0.02**2 * np.eye(3), rtol=1e-15)
    np.testing.assert_allclose(cov[1], 0.01**2 * np.eye(3), rtol=1e-15)
