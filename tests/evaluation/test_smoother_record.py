"""The smoother's record read back from an output's metadata (``smoother_*`` keys)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lislam_cli.core import so3
from lislam_cli.evaluation.smoother_record import read_record


def _meta(**changes: str) -> dict[str, str]:
    q = so3.to_quaternion_xyzw(so3.exp(math.radians(3.0) * np.array([0.6, 0.0, 0.8])))
    meta = {
        "smoother_converged": "true",
        "smoother_reason": "",
        "smoother_iterations": "12",
        "smoother_initial_cost": "1e6",
        "smoother_final_cost": "4543.06",
        "smoother_solves": "3",
        "smoother_rotation_xyzw": " ".join(repr(float(v)) for v in q),
        "smoother_rotation_sigma": f"{math.radians(0.02)!r} {math.radians(0.03)!r} 0.001",
        "smoother_rotation_estimated": "true",
        "smoother_time_offset": "0.0042",
        "smoother_time_offset_sigma": "0.00015",
        "smoother_time_offset_estimated": "true",
        "smoother_translation": "0.0 0.0 0.0",
        "smoother_translation_sigma": "nan nan nan",
        "smoother_translation_estimated": "false",
        "smoother_rests": "2",
        "smoother_rest_seconds": "54.1",
        "smoother_residual_scale_detections": "0.97",
        "smoother_residual_scale_imu": "0.1",
    }
    return meta | changes


def test_the_record_in_the_reports_units() -> None:
    r = read_record(_meta())
    assert r is not None
    assert r.converged
    assert (r.solves, r.iterations, r.final_cost) == (3, 12, 4543.06)
    assert r.rotation_deg == pytest.approx(3.0, abs=1e-9)
    assert r.rotation_sigma_deg == pytest.approx((0.02, 0.03, math.degrees(0.001)))
    assert r.time_offset_ms == pytest.approx(4.2)
    assert r.time_offset_sigma_ms == pytest.approx(0.15)
    assert r.translation_mm is None  # not estimated
    assert (r.rests, r.rest_seconds) == (2, 54.1)
    assert (r.residual_scale_detections, r.residual_scale_imu) == (0.97, 0.1)
    assert r.as_dict()["time_offset_ms"] == pytest.approx(4.2)


def test_translation_estimated_in_millimetres() -> None:
    r = read_record(
        _meta(
            smoother_translation_estimated="true",
            smoother_translation="-0.0059 0.0043 -0.0094",
            smoother_translation_sigma="0.0014 0.0011 0.0012",
        )
    )
    assert r is not None
    assert r.translation_mm == pytest.approx((-5.9, 4.3, -9.4))
    assert r.translation_sigma_mm == pytest.approx((1.4, 1.1, 1.2))


def test_older_and_failed_runs() -> None:
    assert read_record({"version": "x"}) is None  # no smoother
    old = {k: v for k, v in _meta().items() if "residual" not in k}
    r = read_record(old)  # written before the residuals were
    assert r is not None
    assert math.isnan(r.residual_scale_detections)
    failed = read_record({"smoother_converged": "false", "smoother_reason": "no convergence"})
    assert failed is not None
    assert not failed.converged
    assert failed.reason == "no convergence"
    assert failed.rotation_deg is None


def test_a_held_rotation_keeps_what_the_test_saw() -> None:
    seen = so3.to_quaternion_xyzw(so3.exp(math.radians(0.4) * np.array([0.0, 0.0, 1.0])))
    r = read_record(
        _meta(
            smoother_rotation_estimated="false",
            smoother_rotation_xyzw="0.0 0.0 0.0 1.0",
            smoother_rotation_sigma="nan nan nan",
            smoother_rotation_statistic="2.7",
            smoother_rotation_tested_xyzw=" ".join(repr(float(v)) for v in seen),
        )
    )
    assert r is not None
    assert r.rotation_deg is None
    assert r.rotation_held_deg == pytest.approx(0.4, abs=1e-9)
    assert r.rotation_statistic == 2.7
    assert math.isnan(read_record(_meta()).rotation_statistic)  # type: ignore[union-attr]
    assert read_record(_meta()).rotation_held_deg is None  # type: ignore[union-attr]
