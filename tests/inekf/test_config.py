"""``estimator`` and ``inekf`` in the run configuration: defaults, values, errors."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import yaml

from lislam_cli.config.runconfig import RunConfig, config_from_dict, load_config
from lislam_cli.errors import ConfigError
from lislam_cli.inekf.filter import ImuNoise, InekfSettings, InitialStd


def test_defaults_are_the_observer_and_peers_noise() -> None:
    cfg = RunConfig()
    assert cfg.estimator == "observer"
    assert cfg.inekf == InekfSettings()
    assert cfg.inekf.imu == ImuNoise(gyro=0.01, accel=0.1, gyro_bias=1e-4, accel_bias=1e-3)
    assert cfg.inekf.landmark == 0.01
    assert cfg.inekf.initial_std.attitude == 1.0
    assert math.isclose(cfg.inekf.initial_std.accel_bias**2, 0.1)
    assert config_from_dict({}) == cfg


def test_values_and_gravity_from_the_observer(tmp_path: Path) -> None:
    path = tmp_path / "c.yaml"
    path.write_text(
        "estimator: inekf\n"
        "observer: {gravity: [0, 0, 9.81]}\n"
        "inekf:\n"
        "  imu: {gyro: 0.002, accel_bias: 5.0e-4}\n"
        "  landmark: 0.03\n"
        "  initial_std: {attitude: 0.1}\n"
    )
    cfg = load_config(path)
    assert cfg.estimator == "inekf"
    assert cfg.inekf.imu == ImuNoise(gyro=0.002, accel_bias=5e-4)
    assert cfg.inekf.landmark == 0.03
    assert cfg.inekf.initial_std == InitialStd(attitude=0.1)
    assert cfg.inekf.gravity == cfg.observer.gravity
    assert tuple(cfg.inekf.gravity.vector) == (0.0, 0.0, 9.81)
    assert config_from_dict(cfg.as_dict()) == cfg  # the output's metadata reads back


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({"estimator": "ekf"}, "estimator must be one of observer, inekf"),
        ({"inekf": {"gyro": 0.1}}, "unknown config key inekf.gyro"),
        ({"inekf": {"imu": {"gyro_noise": 0.1}}}, "unknown config key inekf.imu.gyro_noise"),
        ({"inekf": {"imu": {"accel": -1.0}}}, "inekf.imu.accel must be a finite number > 0"),
        ({"inekf": {"imu": {"accel": "big"}}}, "inekf.imu.accel must be a number"),
        ({"inekf": {"landmark": 0}}, "inekf.landmark must be a finite number > 0"),
        ({"inekf": {"initial_std": {"position": 0.0}}}, "inekf.initial_std.position must be"),
        ({"inekf": []}, "inekf must be a mapping"),
        ({"inekf": {"extrinsic_rotation": -0.1}}, "inekf.extrinsic_rotation must be a finite"),
        (
            {"observer": {"gains": "information"}, "inekf": {"extrinsic_rotation": 0.1}},
            "inekf.extrinsic_rotation: the camera-IMU rotation is estimated by the dense",
        ),
    ],
)
def test_bad_values_name_the_key(data: dict[str, object], message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        config_from_dict(data)


def test_readme_documents_the_keys_with_the_defaults() -> None:
    readme = (Path(__file__).resolve().parents[2] / "README.md").read_text(encoding="utf-8")
    block = readme[readme.index("```yaml\nobserver:") + len("```yaml\n") :]
    data = yaml.safe_load(block[: block.index("```")])
    assert data["estimator"] == "observer"
    documented = config_from_dict({"inekf": data["inekf"]}).inekf
    default = InekfSettings()
    assert documented.imu == default.imu
    assert documented.landmark == default.landmark
    assert documented.extrinsic_rotation == default.extrinsic_rotation == 0.0
    for name, value in vars(default.initial_std).items():
        assert getattr(documented.initial_std, name) == pytest.approx(value, rel=1e-3)


def test_extrinsic_rotation_is_opt_in_and_reads_back() -> None:
    """Absent or 0: not estimated and not in the metadata (outputs as before); > 0: a
    state with that prior, written to the metadata and read back."""
    off = config_from_dict({"estimator": "inekf"})
    assert not off.inekf.estimates_extrinsic
    assert "extrinsic_rotation" not in off.as_dict()["inekf"]
    assert config_from_dict({"estimator": "inekf", "inekf": {"extrinsic_rotation": 0}}) == off
    on = config_from_dict({"estimator": "inekf", "inekf": {"extrinsic_rotation": 0.1}})
    assert on.inekf.estimates_extrinsic
    assert on.inekf.extrinsic_rotation == 0.1
    assert on.as_dict()["inekf"]["extrinsic_rotation"] == 0.1
    assert config_from_dict(on.as_dict()) == on
