"""``smoother:`` of the configuration: defaults, forms, validation, the metadata view."""

from __future__ import annotations

import pytest

from lislam_cli.config.runconfig import RunConfig, config_from_dict
from lislam_cli.config.smoother import SmootherSettings, parse_smoother
from lislam_cli.errors import ConfigError


def test_defaults_follow_the_extra() -> None:
    s = SmootherSettings()
    assert s.enabled is None
    assert s.active(True)
    assert not s.active(False)
    assert not SmootherSettings(enabled=False).active(True)
    assert SmootherSettings(enabled=True).active(False)  # the run then says gtsam is missing


def test_forms() -> None:
    assert parse_smoother(False).enabled is False
    assert parse_smoother(True).enabled is True
    s = config_from_dict({"smoother": {"enabled": False, "landmark_noise": 0.02}}).smoother
    assert s == SmootherSettings(enabled=False, landmark_noise=0.02)
    assert config_from_dict({"smoother": False}).smoother.enabled is False
    fixed = {"estimate_rotation": False, "estimate_time_offset": False, "robust": "huber"}
    s = config_from_dict({"smoother": fixed}).smoother
    assert (s.estimate_rotation, s.estimate_time_offset, s.robust) == (False, False, "huber")
    long = {"estimate_translation": True, "segment_length": 60, "segment_overlap": 5.0}
    s = config_from_dict({"smoother": long}).smoother
    assert (s.estimate_translation, s.segment_length, s.segment_overlap) == (True, 60.0, 5.0)
    assert SmootherSettings().detect_rest is True
    assert SmootherSettings().rotation_significance == 0.999
    s = config_from_dict({"smoother": {"rotation_significance": 0}}).smoother
    assert s.rotation_significance == 0.0  # 0: the correction always kept
    assert config_from_dict({"smoother": {"detect_rest": False}}).smoother.detect_rest is False


@pytest.mark.parametrize(
    ("data", "match"),
    [
        ({"nope": 1}, "unknown config key smoother.nope"),
        ({"gyro_noise": 0}, "smoother.gyro_noise must be finite and > 0"),
        ({"gyro_noise": "x"}, "smoother.gyro_noise must be a number"),
        ({"robust": "tukey"}, "smoother.robust must be one of"),
        ({"max_iterations": 0}, "smoother.max_iterations must be an integer >= 1"),
        ({"estimate_rotation": 1}, "smoother.estimate_rotation must be true or false"),
        ({"estimate_translation": "yes"}, "smoother.estimate_translation must be true or"),
        ({"detect_rest": "no"}, "smoother.detect_rest must be true or false"),
        ({"segment_length": -1.0}, "smoother.segment_length must be finite and > 0"),
        ({"translation_solves": 0}, "smoother.translation_solves must be an integer >= 1"),
        ({"cost_tolerance": 0.0}, "smoother.cost_tolerance must be finite and > 0"),
        ({"relative_tolerance": 1e-6}, "relative_tolerance was replaced by smoother.cost_tol"),
        ({"rotation_significance": 1.0}, r"smoother.rotation_significance must be in \[0, 1\)"),
        ({"rotation_significance": -0.1}, r"smoother.rotation_significance must be in \[0, 1\)"),
        ({"rotation_significance": True}, "smoother.rotation_significance must be a number"),
    ],
)
def test_bad_values(data: dict[str, object], match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        config_from_dict({"smoother": data})


def test_metadata_only_when_on() -> None:
    """Runs without the smoother keep the configuration text (and outputs) they had."""
    assert "smoother" not in RunConfig().as_dict()
    assert "smoother" not in RunConfig(smoother=SmootherSettings(enabled=False)).as_dict()
    on = RunConfig(smoother=SmootherSettings(enabled=True)).as_dict()
    assert on["smoother"]["landmark_noise"] == SmootherSettings().landmark_noise
