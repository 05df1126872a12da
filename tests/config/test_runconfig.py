"""The run configuration: YAML in, a validated frozen ``RunConfig`` out, and back."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from lislam_cli.config.runconfig import (
    BACKENDS,
    DEFAULT_BIAS,
    DEFAULT_GAINS,
    RunConfig,
    config_from_dict,
    load_config,
)
from lislam_cli.errors import ConfigError
from lislam_cli.observer.gains import ROS_GRAVITY
from lislam_cli.observer.reference import BiasSettings, GateSettings, LandmarkInit, ObserverForm

CUSTOM: dict[str, Any] = {
    "observer": {
        "gains": {"k_R": 1.5, "k_v": 5.0, "k_x": 1.0, "k_p": 3.0},
        "gravity": [0.0, 0.0, -9.7],
        "form": "sum",
        "landmark_init": "zero",
        "max_correction_dt": 0.05,
        "bias": {"k_tilt": 0.2, "k_rot": 4.0, "settle": 0.05, "decay_floor": 0.1},
        "gate": {"factor": 4.0, "min_distance": 0.3, "reinit_after": 2},
        "warmup": 2.0,
        "prepass": {"duration": 30.0, "hold": 2.0, "average": 0.5},
    },
    "initial": {
        "attitude": {"rpy": [0.1, -0.2, 0.3]},
        "velocity": [1.0, 0.0, 0.0],
        "position": [0.0, 2.0, 0.0],
        "gyro_bias": [0.001, 0.0, 0.0],
        "accel_bias": [0.0, 0.0, 0.02],
    },
    "topics": {"imu": "/imu0", "landmarks": "/tags"},
    "frames": {"imu": "imu4"},
    "detections": {"time_offset": 0.01},
    "ground_truth": {"body_frame": "marker"},
    "map_frame": "world",
    "reorder_window": 0.25,
    "backend": "numpy",
}


def test_no_file_and_an_empty_file_are_the_defaults(tmp_path: Path) -> None:
    empty = tmp_path / "empty.yaml"
    empty.write_text("")
    assert load_config(None) == load_config(empty) == config_from_dict({}) == RunConfig()
    obs = RunConfig().observer
    assert (obs.gains, obs.gravity, obs.bias) == (DEFAULT_GAINS, ROS_GRAVITY, DEFAULT_BIAS)
    assert obs.form is ObserverForm.NORMALISED
    assert obs.landmark_init is LandmarkInit.MEASUREMENT


def test_every_key_is_read() -> None:
    c = config_from_dict(CUSTOM, Path("/cfg"))
    obs = c.observer
    assert (obs.gains.k_R, obs.gains.k_v, obs.gains.k_x, obs.gains.k_p) == (1.5, 5.0, 1.0, 3.0)
    np.testing.assert_allclose(obs.gravity.vector, [0.0, 0.0, -9.7])
    assert (obs.form, obs.landmark_init) == (ObserverForm.SUM, LandmarkInit.ZERO)
    assert obs.max_correction_dt == 0.05
    assert obs.bias == dataclasses.replace(
        DEFAULT_BIAS, k_tilt=0.2, k_rot=4.0, settle=0.05, decay_floor=0.1
    )
    assert obs.gate == GateSettings(4.0, 0.3, 2)
    assert (obs.warmup, obs.prepass.duration, obs.prepass.average) == (2.0, 30.0, 0.5)
    assert c.initial.velocity == (1.0, 0.0, 0.0)
    assert c.initial.accel_bias == (0.0, 0.0, 0.02)
    assert (c.topics.imu, c.topics.landmarks, c.topics.tf_static) == ("/imu0", "/tags", None)
    assert (c.map_frame, c.reorder_window, c.backend) == ("world", 0.25, "numpy")
    assert c.detections.time_offset_ns == 10_000_000


def test_as_dict_reads_back_as_the_same_config(tmp_path: Path) -> None:
    c = config_from_dict(CUSTOM, tmp_path)
    path = tmp_path / "again.yaml"
    path.write_text(yaml.safe_dump(c.as_dict()))
    again = load_config(path)
    np.testing.assert_allclose(again.initial.R, c.initial.R, atol=1e-15)
    assert dataclasses.replace(again, initial=c.initial) == c


def test_false_switches_an_extension_off() -> None:
    obs = config_from_dict({"observer": {"bias": False, "gate": False, "prepass": False}}).observer
    assert obs.bias == BiasSettings()
    assert not obs.bias.enabled
    assert obs.gate.factor == 0.0
    assert obs.prepass.duration == 0.0


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({"observr": {}}, r"unknown config key observr \(allowed: backend, detections"),
        ({"observer": {"gains": {"k_y": 1}}}, r"unknown config key observer\.gains\.k_y"),
        ({"observer": {"gains": {"k_R": "2"}}}, r"observer\.gains\.k_R must be a number"),
        ({"observer": {"gains": {"k_R": True}}}, r"observer\.gains\.k_R must be a number"),
        ({"observer": {"gains": {"k_v": float("nan")}}}, r"observer\.gains\.k_v must be finite"),
        ({"observer": {"gains": {"k_R": -1.0}}}, r"config key observer\.gains: "),
        ({"observer": {"gravity": [0, 0]}}, r"observer\.gravity must be a list of 3 numbers"),
        ({"observer": {"gravity": [0, 0, 0]}}, r"config key observer\.gravity: "),
        ({"observer": {"form": "mean"}}, r"observer\.form must be one of sum, normalised"),
        ({"observer": {"max_correction_dt": 0}}, r"max_correction_dt must be > 0"),
        ({"observer": {"bias": {"k_tilt": -1}}}, r"observer\.bias\.k_tilt must be >= 0"),
        ({"observer": {"bias": {"decay_floor": 2}}}, r"observer\.bias\.decay_floor must be <= 1"),
        ({"observer": {"bias": {"rot_window": 0}}}, r"observer\.bias\.rot_window was removed"),
        ({"observer": {"bias": {"rot_ref": 0.5}}}, r"observer\.bias\.rot_ref was removed"),
        ({"observer": {"bias": {"k_yaw": 0}}}, r"observer\.bias\.k_yaw was removed"),
        ({"observer": {"gate": {"reinit_after": 0}}}, r"reinit_after must be an integer >= 1"),
        ({"observer": {"gate": {"factor": -1}}}, r"factor and min_distance must be >= 0"),
        ({"observer": {"warmup": -1}}, r"observer\.warmup must be >= 0"),
        ({"observer": {"prepass": {"average": 1.5}}}, r"prepass\.average must be <= 1"),
        ({"observer": []}, r"config key observer must be a mapping, got list"),
        ({"observer": {1: 2}}, r"config key observer has a non-string key 1"),
        ({"initial": {"attitude": {}}}, r"needs exactly one of rotation_vector"),
        ({"initial": {"attitude": {"euler": [0, 0, 0]}}}, r"key initial\.attitude\.euler"),
        ({"initial": {"attitude": {"quaternion_xyzw": [0, 0, 0, 0]}}}, r"must be nonzero"),
        ({"initial": {"velocity": [0, 0, "x"]}}, r"initial\.velocity\[2\] must be a number"),
        ({"topics": {"imu": ""}}, r"topics\.imu must be a topic name"),
        ({"topics": {"camera": "/c"}}, r"unknown config key topics\.camera"),
        ({"backend": "cuda"}, r"backend must be one of auto, numba, numpy"),
        ({"reorder_window": -0.1}, r"reorder_window must be >= 0"),
        ({"map_frame": ""}, r"map_frame must be a frame name"),
    ],
)  # fmt: skip
def test_bad_values_name_the_key(data: dict[str, Any], message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        config_from_dict(data)


def test_attitude_forms_agree() -> None:
    def R(attitude: dict[str, Any]) -> np.ndarray:
        return np.array(config_from_dict({"initial": {"attitude": attitude}}).initial.R)

    quarter = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # yaw 90 deg
    half = float(np.sqrt(0.5))
    for attitude in (
        {"rotation_vector": [0.0, 0.0, np.pi / 2]},
        {"quaternion_xyzw": [0.0, 0.0, half, half]},
        {"rpy": [0.0, 0.0, np.pi / 2]},
    ):
        np.testing.assert_allclose(R(attitude), quarter, atol=1e-12)


def test_file_errors_name_the_file(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("observer: [unclosed\n")
    with pytest.raises(ConfigError, match=r"bad\.yaml: not valid YAML"):
        load_config(bad)
    bad.write_text("- a list\n")
    with pytest.raises(ConfigError, match=r"bad\.yaml: a config file must be a YAML mapping"):
        load_config(bad)
    bad.write_text("backend: gpu\n")
    with pytest.raises(ConfigError, match=r"bad\.yaml: config key backend must be one of"):
        load_config(bad)
    with pytest.raises(ConfigError, match=r"missing\.yaml: cannot read config"):
        load_config(tmp_path / "missing.yaml")


def test_relative_paths_are_relative_to_the_config_file(tmp_path: Path) -> None:
    path = tmp_path / "run.yaml"
    path.write_text("ground_truth:\n  map_file: maps/true.csv\n")
    assert load_config(path).ground_truth.map_file == tmp_path / "maps" / "true.csv"


def test_backends_are_the_documented_choices() -> None:
    assert BACKENDS == ("auto", "numba", "numpy")
    assert RunConfig().backend == "auto"
