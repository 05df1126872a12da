"""Run configuration: YAML in, a validated frozen ``RunConfig`` out.

Unknown keys, wrong types and inadmissible values are ``ConfigError`` naming the key.
With no file the defaults are chosen for real logs: ROS gravity (z up, 9.81 m/s^2),
the normalised form, landmarks initialised from their first measurement.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from numpy.typing import NDArray

from lislam_cli.config.inputs import (
    DetectionConfig,
    FrameConfig,
    GroundTruthConfig,
    parse_detections,
    parse_frames,
    parse_ground_truth,
)
from lislam_cli.config.smoother import SmootherSettings, parse_smoother
from lislam_cli.config.validate import check_keys, choice, mapping, number, vector
from lislam_cli.core import so3
from lislam_cli.errors import ConfigError
from lislam_cli.inekf.filter import (
    HANDOVER_STARTS,
    HandoverSettings,
    ImuNoise,
    InekfSettings,
    InitialStd,
)
from lislam_cli.observer.gains import ROS_GRAVITY, Gains, Gravity
from lislam_cli.observer.initial import InitialEstimate
from lislam_cli.observer.reference import (
    BiasSettings,
    GateSettings,
    LandmarkInit,
    ObserverForm,
    ObserverSettings,
    PrepassSettings,
)

__all__ = ["DEFAULT_GAINS", "ESTIMATORS", "RunConfig", "TopicConfig", "load_config", "yaml_problem"]

Array = NDArray[np.float64]

DEFAULT_GAINS = Gains(k_R=2.0, k_v=6.0, k_x=3.0, k_p=2.0)
# Chosen on semi-real EuRoC logs (benchmarks/robustness.py, docs/robustness.md).
DEFAULT_BIAS = BiasSettings(
    k_tilt=0.1,
    k_map=0.3,
    k_accel=1.0,
    k_rot=10.0,
    gyro_max=0.2,
    accel_max=0.5,
    settle=0.1,
    rot_after=5.0,
    decay=30.0,
    decay_floor=0.05,
    decay_after=15.0,
)
DEFAULT_GATE = GateSettings(factor=5.0, min_distance=0.5, reinit_after=3)
DEFAULT_WARMUP = 10.0  # [s] landmarks seen before are re-initialised after it
DEFAULT_PREPASS = PrepassSettings(duration=60.0, hold=4.0, average=0.25)  # bias warm start


@dataclass(frozen=True)
class TopicConfig:
    """Topic names; ``None`` means found by message type (see ``run.pipeline.resolve_topics``)."""

    imu: str | None = None
    landmarks: str | None = None
    ground_truth_pose: str | None = None
    ground_truth_velocity: str | None = None
    ground_truth_map: str | None = None
    tf_static: str | None = None
    camera_info: str | None = None  # the intrinsics of pixel-corner detections


#: ``backend``: the compiled core (numba) or the numpy reference; same results to 1e-12.
BACKENDS = ("auto", "numba", "numpy")
#: ``estimator``: the synchronous observer, the invariant-EKF baseline (``inekf/``), or the
#: observer handing over to the baseline once its estimate passes a chi-square test.
ESTIMATORS = ("observer", "inekf", "observer+inekf")
#: ``observer.gains`` as a word: the paper's constant gains (the mapping's values, the
#: defaults when absent) or gains from information (``inekf.star``, ``docs/observer.md``).
GAIN_MODES = ("constant", "information")


@dataclass(frozen=True)
class RunConfig:
    """Everything ``lislam run`` needs besides the paths."""

    observer: ObserverSettings = field(
        default_factory=lambda: ObserverSettings(
            DEFAULT_GAINS,
            ROS_GRAVITY,
            bias=DEFAULT_BIAS,
            gate=DEFAULT_GATE,
            warmup=DEFAULT_WARMUP,
            prepass=DEFAULT_PREPASS,
        )
    )
    initial: InitialEstimate = field(default_factory=InitialEstimate)
    topics: TopicConfig = field(default_factory=TopicConfig)
    frames: FrameConfig = field(default_factory=FrameConfig)  # see config/inputs.py
    detections: DetectionConfig = field(default_factory=DetectionConfig)
    ground_truth: GroundTruthConfig = field(default_factory=GroundTruthConfig)
    map_frame: str = "map"
    reorder_window: float = 0.5  # [s] stamps may arrive this much out of order
    backend: str = "auto"  # the observer core: auto (numba if installed), numba, numpy
    estimator: str = "observer"  # or "inekf": the invariant-EKF baseline
    inekf: InekfSettings = field(default_factory=InekfSettings)  # its noise model
    smoother: SmootherSettings = field(default_factory=SmootherSettings)  # config/smoother.py
    handover: HandoverSettings = field(default_factory=HandoverSettings)  # observer+inekf
    #: ``observer.gains``: ``constant`` (the paper's gains, ``observer.gains`` a mapping) or
    #: ``information`` (the constant-gain observer hands over to gains from information,
    #: ``inekf.star``, with the noise model of ``inekf:``)
    gain_mode: str = "constant"

    def as_dict(self) -> dict[str, Any]:
        """A plain, YAML-serialisable view (written into the output's metadata).

        ``smoother`` is in it only when it is on (``enabled: true``, as ``lislam run``
        resolves it), so the outputs of runs without it do not change.
        """
        smooth = {"smoother": self.smoother.as_dict()} if self.smoother.enabled else {}
        return self._base_dict() | smooth

    def _base_dict(self) -> dict[str, Any]:
        obs = self.observer
        constant = {
            "k_R": obs.gains.k_R,
            "k_v": obs.gains.k_v,
            "k_x": obs.gains.k_x,
            "k_p": obs.gains.k_p,
        }
        return {
            "observer": {
                "gains": constant if self.gain_mode == "constant" else self.gain_mode,
                "gravity": [float(c) for c in obs.gravity.vector],
                "form": obs.form.value,
                "landmark_init": obs.landmark_init.value,
                "max_correction_dt": obs.max_correction_dt,
                "bias": dataclasses.asdict(obs.bias),
                "gate": {
                    "factor": obs.gate.factor,
                    "min_distance": obs.gate.min_distance,
                    "reinit_after": obs.gate.reinit_after,
                },
                "warmup": obs.warmup,
                "prepass": {
                    "duration": obs.prepass.duration,
                    "hold": obs.prepass.hold,
                    "average": obs.prepass.average,
                },
            },
            "initial": {
                "attitude": {"quaternion_xyzw": so3.to_quaternion_xyzw(self.initial.R).tolist()},
                "velocity": list(self.initial.velocity),
                "position": list(self.initial.position),
                "gyro_bias": list(self.initial.gyro_bias),
                "accel_bias": list(self.initial.accel_bias),
            },
            "topics": {k: v for k, v in vars(self.topics).items() if v is not None},
            "frames": self.frames.as_dict(),
            "detections": self.detections.as_dict(),
            "ground_truth": self.ground_truth.as_dict(),
            "map_frame": self.map_frame,
            "reorder_window": self.reorder_window,
            "backend": self.backend,
            "estimator": self.estimator,
            "inekf": {
                "imu": dict(vars(self.inekf.imu)),
                "landmark": self.inekf.landmark,
                "initial_std": dict(vars(self.inekf.initial_std)),
                # only when estimated: the other runs' metadata stays as it was
                **(
                    {"extrinsic_rotation": self.inekf.extrinsic_rotation}
                    if self.inekf.estimates_extrinsic
                    else {}
                ),
            },
            # only where it is used: the other estimators' metadata stays as it was
            **(
                {"handover": self._handover_dict()}
                if self.estimator == "observer+inekf" or self.gain_mode == "information"
                else {}
            ),
        }

    def _handover_dict(self) -> dict[str, Any]:
        """``handover`` (``start`` only when it is not the default: outputs as before)."""
        out: dict[str, Any] = dict(vars(self.handover))
        if out["start"] == "frame":
            del out["start"]
        return out


def _gains(data: Mapping[str, Any]) -> Gains:
    check_keys("observer.gains", data, {"k_R", "k_v", "k_x", "k_p"})
    values = {
        name: number(f"observer.gains.{name}", data.get(name, getattr(DEFAULT_GAINS, name)))
        for name in ("k_R", "k_v", "k_x", "k_p")
    }
    try:
        return Gains(**values)
    except ConfigError as err:
        raise ConfigError(f"config key observer.gains: {err}") from err


def _fractions_and_rates(
    section: str,
    data: Mapping[str, Any],
    names: tuple[str, ...],
    defaults: object,
    fractions: tuple[str, ...],
) -> dict[str, float]:
    """The numbers ``names`` of ``section`` (the defaults' where absent), each >= 0 and
    the ``fractions`` among them <= 1."""
    check_keys(section, data, set(names))
    values = {n: number(f"{section}.{n}", data.get(n, getattr(defaults, n))) for n in names}
    for n, value in values.items():
        if value < 0.0:
            raise ConfigError(f"config key {section}.{n} must be >= 0, got {value}")
        if n in fractions and value > 1.0:
            raise ConfigError(f"config key {section}.{n} must be <= 1, got {value}")
    return values


def _bias(data: Mapping[str, Any]) -> BiasSettings:
    for key in ("rot_window", "rot_ref", "k_yaw"):
        if key in data:
            raise ConfigError(
                f"config key observer.bias.{key} was removed (issue 15 item 4): it was off by "
                "default and never adopted (docs/observer.md, section 5)"
            )
    names = tuple(f.name for f in dataclasses.fields(BiasSettings))
    values = _fractions_and_rates("observer.bias", data, names, DEFAULT_BIAS, ("decay_floor",))
    return BiasSettings(**values)


def _gate(data: Mapping[str, Any]) -> GateSettings:
    check_keys("observer.gate", data, {"factor", "min_distance", "reinit_after"})
    factor = number("observer.gate.factor", data.get("factor", DEFAULT_GATE.factor))
    dist = number("observer.gate.min_distance", data.get("min_distance", DEFAULT_GATE.min_distance))
    again = data.get("reinit_after", DEFAULT_GATE.reinit_after)
    if isinstance(again, bool) or not isinstance(again, int) or again < 1:
        raise ConfigError(
            f"config key observer.gate.reinit_after must be an integer >= 1, got {again!r}"
        )
    if factor < 0.0 or dist < 0.0:
        raise ConfigError("config keys observer.gate.factor and min_distance must be >= 0")
    return GateSettings(factor, dist, again)


def _observer(data: Mapping[str, Any]) -> ObserverSettings:
    allowed = {
        "gains",
        "gravity",
        "form",
        "landmark_init",
        "max_correction_dt",
        "bias",
        "gate",
        "warmup",
        "prepass",
    }
    check_keys("observer", data, allowed)
    gains = _gains(mapping("observer.gains", data.get("gains", {})))
    gravity = ROS_GRAVITY
    if "gravity" in data:
        vec = vector("observer.gravity", data["gravity"])
        try:
            gravity = Gravity.from_vector((vec[0], vec[1], vec[2]))
        except ConfigError as err:
            raise ConfigError(f"config key observer.gravity: {err}") from err
    form = ObserverForm(
        choice("observer.form", data.get("form", "normalised"), [f.value for f in ObserverForm])
    )
    init = LandmarkInit(
        choice(
            "observer.landmark_init",
            data.get("landmark_init", "measurement"),
            [i.value for i in LandmarkInit],
        )
    )
    max_dt = number("observer.max_correction_dt", data.get("max_correction_dt", 0.1))
    if max_dt <= 0.0:
        raise ConfigError(f"config key observer.max_correction_dt must be > 0, got {max_dt}")
    # ``bias: false`` / ``gate: false`` switch an extension off whatever the defaults are
    raw_bias, raw_gate = data.get("bias", {}), data.get("gate", {})
    bias = BiasSettings() if raw_bias is False else _bias(mapping("observer.bias", raw_bias))
    gate = GateSettings() if raw_gate is False else _gate(mapping("observer.gate", raw_gate))
    warmup = number("observer.warmup", data.get("warmup", DEFAULT_WARMUP))
    if warmup < 0.0:
        raise ConfigError(f"config key observer.warmup must be >= 0, got {warmup}")
    raw_prepass = data.get("prepass", {})
    prepass = (
        PrepassSettings()
        if raw_prepass is False
        else _prepass(mapping("observer.prepass", raw_prepass))
    )
    return ObserverSettings(gains, gravity, form, init, max_dt, bias, gate, warmup, prepass)


def _rotation(data: Any) -> Array:
    key = "initial.attitude"
    m = mapping(key, data)
    if len(m) != 1:
        raise ConfigError(
            f"config key {key} needs exactly one of rotation_vector, quaternion_xyzw, rpy"
        )
    kind, value = next(iter(m.items()))
    if kind == "rotation_vector":
        return so3.exp(np.array(vector(f"{key}.rotation_vector", value)))
    if kind == "quaternion_xyzw":
        q = np.array(vector(f"{key}.quaternion_xyzw", value, 4))
        if np.linalg.norm(q) < 1e-9:
            raise ConfigError(f"config key {key}.quaternion_xyzw must be nonzero")
        return so3.from_quaternion_xyzw(q)
    if kind == "rpy":
        r, p, y = vector(f"{key}.rpy", value)
        return so3.from_rpy(r, p, y)
    raise ConfigError(
        f"unknown config key {key}.{kind} (allowed: quaternion_xyzw, rotation_vector, rpy)"
    )


def _initial(data: Mapping[str, Any]) -> InitialEstimate:
    keys = {"attitude", "velocity", "position", "gyro_bias", "accel_bias"}
    check_keys("initial", data, keys)
    R = _rotation(data["attitude"]) if "attitude" in data else np.eye(3)
    v = vector("initial.velocity", data.get("velocity", [0.0, 0.0, 0.0]))
    x = vector("initial.position", data.get("position", [0.0, 0.0, 0.0]))
    bg = vector("initial.gyro_bias", data.get("gyro_bias", [0.0, 0.0, 0.0]))
    ba = vector("initial.accel_bias", data.get("accel_bias", [0.0, 0.0, 0.0]))
    return InitialEstimate(
        tuple(tuple(float(c) for c in row) for row in R),
        (v[0], v[1], v[2]),
        (x[0], x[1], x[2]),
        (bg[0], bg[1], bg[2]),
        (ba[0], ba[1], ba[2]),
    )


def _prepass(data: Mapping[str, Any]) -> PrepassSettings:
    names = ("duration", "hold", "average")
    values = _fractions_and_rates("observer.prepass", data, names, DEFAULT_PREPASS, ("average",))
    return PrepassSettings(**values)


def _inekf(data: Mapping[str, Any], gravity: Gravity) -> InekfSettings:
    """The baseline's noise model; its gravity is the observer's (``observer.gravity``)."""
    check_keys("inekf", data, {"imu", "landmark", "initial_std", "extrinsic_rotation"})

    def numbers(section: str, cls: type[ImuNoise] | type[InitialStd]) -> dict[str, float]:
        raw = mapping(f"inekf.{section}", data.get(section, {}))
        names = set(cls.__dataclass_fields__)
        check_keys(f"inekf.{section}", raw, names)
        return {n: number(f"inekf.{section}.{n}", v) for n, v in raw.items()}

    default = InekfSettings()
    try:
        return InekfSettings(
            gravity,
            ImuNoise(**numbers("imu", ImuNoise)),
            number("inekf.landmark", data.get("landmark", default.landmark)),
            InitialStd(**numbers("initial_std", InitialStd)),
            number(
                "inekf.extrinsic_rotation",
                data.get("extrinsic_rotation", default.extrinsic_rotation),
            ),
        )
    except ConfigError as err:
        raise ConfigError(f"config key {err}") from err


def _handover(data: Mapping[str, Any]) -> HandoverSettings:
    """The hand-over of ``estimator: observer+inekf`` (``docs/inekf.md``)."""
    check_keys("handover", data, set(HandoverSettings.__dataclass_fields__))
    values: dict[str, Any] = {
        n: number(f"handover.{n}", v) for n, v in data.items() if n != "start"
    }
    if "start" in data:
        values["start"] = choice("handover.start", data["start"], list(HANDOVER_STARTS))
    try:
        return HandoverSettings(**values)
    except ConfigError as err:
        raise ConfigError(f"config key {err}") from err


def _topics(data: Mapping[str, Any]) -> TopicConfig:
    names = set(TopicConfig.__dataclass_fields__)
    check_keys("topics", data, names)
    values: dict[str, str | None] = {}
    for name, value in data.items():
        if value is not None and not (isinstance(value, str) and value):
            raise ConfigError(f"config key topics.{name} must be a topic name, got {value!r}")
        values[name] = value
    return TopicConfig(**values)


def config_from_dict(data: Mapping[str, Any], base: Path | None = None) -> RunConfig:
    """Validate a parsed YAML document (``base``: the directory of relative paths)."""
    inputs = {"frames", "detections", "ground_truth"}  # config/inputs.py
    top = {"observer", "initial", "topics", "map_frame", "reorder_window", "backend"}
    top |= {"estimator", "inekf", "handover"}
    top |= {"smoother"}
    check_keys("", data, top | inputs)
    backend = data.get("backend", "auto")
    if backend not in BACKENDS:
        raise ConfigError(
            f"config key backend must be one of {', '.join(BACKENDS)}, got {backend!r}"
        )
    window = number("reorder_window", data.get("reorder_window", 0.5))
    if window < 0.0:
        raise ConfigError(f"config key reorder_window must be >= 0, got {window}")
    map_frame = data.get("map_frame", "map")
    if not isinstance(map_frame, str) or not map_frame:
        raise ConfigError(f"config key map_frame must be a frame name, got {map_frame!r}")
    estimator = choice("estimator", data.get("estimator", "observer"), list(ESTIMATORS))
    raw_observer = dict(mapping("observer", data.get("observer", {})))
    gain_mode = "constant"
    if isinstance(raw_observer.get("gains"), str):
        gain_mode = choice("observer.gains", raw_observer.pop("gains"), list(GAIN_MODES))
        if gain_mode == "information" and estimator != "observer":
            raise ConfigError(
                "config key observer.gains: information is a gain mode of estimator: "
                f"observer, not of {estimator}"
            )
    observer = _observer(raw_observer)
    inekf = _inekf(mapping("inekf", data.get("inekf", {})), observer.gravity)
    if gain_mode == "information" and inekf.estimates_extrinsic:
        raise ConfigError(
            "config key inekf.extrinsic_rotation: the camera-IMU rotation is estimated by the "
            "dense filter (estimator: inekf or observer+inekf), not by observer.gains: information"
        )
    return RunConfig(
        observer=observer,
        initial=_initial(mapping("initial", data.get("initial", {}))),
        topics=_topics(mapping("topics", data.get("topics", {}))),
        frames=parse_frames(mapping("frames", data.get("frames") or {})),
        detections=parse_detections(mapping("detections", data.get("detections") or {})),
        ground_truth=parse_ground_truth(
            mapping("ground_truth", data.get("ground_truth") or {}), base
        ),
        map_frame=map_frame,
        reorder_window=window,
        backend=backend,
        estimator=estimator,
        inekf=inekf,
        smoother=_smoother(data.get("smoother", {})),
        handover=_handover(mapping("handover", data.get("handover", {}))),
        gain_mode=gain_mode,
    )


def _smoother(value: Any) -> SmootherSettings:
    if isinstance(value, bool):
        return parse_smoother(value)
    return parse_smoother(mapping("smoother", value if value is not None else {}))


def yaml_problem(err: yaml.YAMLError) -> str:
    """A YAML error in one line: ``line L, column C: problem (context at line L')``."""
    if not isinstance(err, yaml.MarkedYAMLError) or err.problem_mark is None:
        return str(err).splitlines()[0] if str(err) else type(err).__name__
    mark = err.problem_mark
    text = f"line {mark.line + 1}, column {mark.column + 1}: {err.problem}"
    if err.context and err.context_mark is not None:
        text += f" ({err.context} at line {err.context_mark.line + 1})"
    return text


def load_config(path: Path | None) -> RunConfig:
    """Read and validate a YAML configuration file (``None``: the defaults)."""
    if path is None:
        return RunConfig()
    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as err:
        raise ConfigError(f"{path}: cannot read config: {err}") from err
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as err:
        raise ConfigError(f"{path}: not valid YAML: {yaml_problem(err)}") from err
    if data is None:
        data = {}
    if not isinstance(data, Mapping):
        raise ConfigError(f"{path}: a config file must be a YAML mapping")
    try:
        return config_from_dict(data, Path(path).parent)
    except ConfigError as err:
        raise ConfigError(f"{path}: {err}") from err
