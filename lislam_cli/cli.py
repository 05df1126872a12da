"""The ``lislam`` command line: a thin layer that owns output and exit codes.

Exit codes (README, "Exit codes"): 0 success, 2 bad usage or configuration, 3 an
unreadable or unsuitable log, 4 an output that cannot be written, 5 a partial result,
70 an internal error (a bug: please report it; ``--debug`` shows the traceback).
"""

from __future__ import annotations

import dataclasses
import math
import sys
import threading
import traceback
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated, Any, NoReturn

import typer
import yaml
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    ProgressColumn,
    Task,
    TaskID,
    TextColumn,
    TimeRemainingColumn,
)
from rich.text import Text

from lislam_cli.batch import run_batch
from lislam_cli.config.runconfig import RunConfig, load_config, yaml_problem
from lislam_cli.core import exact
from lislam_cli.errors import ConfigError, LislamError, LogError, ObserverError, OutputError
from lislam_cli.evaluation.alignment import AlignmentMethod
from lislam_cli.evaluation.metrics import EvaluationSettings
from lislam_cli.evaluation.output import read_run
from lislam_cli.inekf.blocks import compile_inekf
from lislam_cli.inekf.star import StarSettings
from lislam_cli.inekf.starblocks import compile_star
from lislam_cli.logs.formats import FORMATS
from lislam_cli.logs.mcap_index import compile_scan
from lislam_cli.observer.blocks import compile_core
from lislam_cli.report.export import export_tum
from lislam_cli.report.page import make_report
from lislam_cli.run.inspection import format_inspection, inspect_log
from lislam_cli.run.pipeline import ErrorSummary, RunResult, run_log
from lislam_cli.sim.devset import CASES as DEV_CASES
from lislam_cli.sim.devset import HOLDOUT_CASES, dev_case, simulate_dev
from lislam_cli.sim.euroc import EurocScenario, load_euroc
from lislam_cli.sim.scenarios import Figure8Scenario, PaperScenario, figure8_from_mapping, simulate
from lislam_cli.sim.write import SIM_DETECTIONS, default_log_name, write_simulation
from lislam_cli.smoother.fit import LABEL as FIT_LABEL
from lislam_cli.smoother.solve import available as smoother_available
from lislam_cli.version import __version__

__all__ = ["EXIT_CODES", "app", "main"]

EXIT_OK = 0
EXIT_USAGE = 2
EXIT_LOG = 3
EXIT_OUTPUT = 4
EXIT_PARTIAL = 5
EXIT_SOME_FAILED = 6
EXIT_INTERNAL = 70
EXIT_INTERRUPTED = 130

EXIT_CODES = {
    EXIT_OK: "success",
    EXIT_USAGE: "bad usage or configuration",
    EXIT_LOG: "unreadable or unsuitable log",
    EXIT_OUTPUT: "output cannot be written",
    EXIT_PARTIAL: "partial result (damaged input processed up to the damage)",
    EXIT_SOME_FAILED: "lislam batch: some logs failed (see the summary)",
    EXIT_INTERNAL: "internal error (a bug)",
    EXIT_INTERRUPTED: "interrupted (Ctrl-C); nothing written",
}

#: ``lislam run``'s note when the default smoother is off because gtsam is missing.
NO_SMOOTHER = (
    "note: the smoother is not installed (pip install '.[smooth]': gtsam), so only the "
    "observer's estimate is written; on every log of the development set the smoother's "
    "position is 3x or more as accurate (docs/robustness.md)"
)

app = typer.Typer(
    rich_markup_mode=None,  # help texts hold units like [s] and [rad/s], not markup
    name="lislam",
    help="Offline landmark-inertial SLAM: the synchronous observer on your logs.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
simulate_app = typer.Typer(
    rich_markup_mode=None,  # help texts hold units like [s] and [rad/s], not markup
    help="Write a simulated log of a scenario (MCAP, ROS 1 bag or ROS 2 bag).",
    no_args_is_help=True,
)
app.add_typer(simulate_app, name="simulate", short_help="Write a simulated log (MCAP or ROS bags).")

_state = {"debug": False}


def _version(value: bool) -> None:
    if value:
        typer.echo(f"lislam {__version__}")
        raise typer.Exit


@app.callback()
def _main(
    version: Annotated[
        bool,
        typer.Option("--version", callback=_version, is_eager=True, help="Print the version."),
    ] = False,
    debug: Annotated[bool, typer.Option("--debug", help="Show tracebacks on errors.")] = False,
) -> None:
    """Offline landmark-inertial SLAM: the synchronous observer on your logs."""
    _state["debug"] = debug


def _fail(code: int, message: str) -> NoReturn:
    typer.echo(f"lislam: error: {message}", err=True)
    raise typer.Exit(code)


@contextmanager
def _errors() -> Iterator[None]:
    """Turn library errors into one line and an exit code."""
    try:
        yield
    except (ConfigError, ObserverError) as err:
        _maybe_trace()
        _fail(EXIT_USAGE, str(err))
    except LogError as err:
        _maybe_trace()
        _fail(EXIT_LOG, str(err))
    except OutputError as err:
        _maybe_trace()
        _fail(EXIT_OUTPUT, str(err))
    except LislamError as err:  # pragma: no cover - every subclass is listed above
        _maybe_trace()
        _fail(EXIT_INTERNAL, str(err))
    except KeyboardInterrupt:
        _fail(EXIT_INTERRUPTED, "interrupted")


def _maybe_trace() -> None:
    """With ``--debug``, the traceback of the error being handled (the exit code stays)."""
    if _state["debug"]:
        typer.echo(traceback.format_exc().rstrip(), err=True)


class _RateColumn(ProgressColumn):
    """Items per second (blank until rich has measured a speed)."""

    def render(self, task: Task) -> Text:
        speed = task.finished_speed or task.speed
        return Text("" if speed is None else f"{speed:,.0f} {task.fields['unit']}/s")


_Update = Callable[[int, int], None]


@contextmanager
def _progress(*tasks: tuple[str, str]) -> Iterator[list[_Update] | None]:
    """Progress bars on stderr when it is a terminal (none in pipes and tests): one per
    ``(label, unit)``, each updated with ``(done, total)``; a bar shows from its first update."""
    if not sys.stderr.isatty():
        yield None
        return
    with Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[unit]}"),
        _RateColumn(),
        TimeRemainingColumn(),
        transient=True,
    ) as bar:
        updates: list[_Update] = []
        for label, unit in tasks:
            task = bar.add_task(label, total=None, unit=unit, visible=False)

            def update(done: int, total: int, task: TaskID = task) -> None:
                bar.update(task, completed=done, total=total, visible=True)

            updates.append(update)
        yield updates


def _compile(cfg: RunConfig) -> None:
    """Compile the estimator's core; say so when it takes a while (the first run only)."""
    core = {"inekf": "invariant-EKF", "observer+inekf": "observer and invariant-EKF"}.get(
        cfg.estimator, "observer"
    )
    note = threading.Timer(
        1.5,
        lambda: typer.echo(
            f"lislam: compiling the {core} core for this machine (first run only, "
            "about half a minute)...",
            err=True,
        ),
    )
    note.daemon = True
    note.start()
    try:  # each under its group's compile lock: of two first runs one compiles, one loads
        if cfg.estimator in ("inekf", "observer+inekf"):
            compile_inekf(cfg.inekf, cfg.backend)
        if cfg.gain_mode == "information":
            compile_star(StarSettings(cfg.inekf), cfg.backend)
        if cfg.estimator != "inekf":
            compile_core(cfg.observer, cfg.backend)
        compile_scan()
        exact.warm()
    finally:
        note.cancel()


def _smoothing(cfg: RunConfig, no_smooth: bool) -> RunConfig:
    """``--no-smooth`` over the configuration's ``smoother.enabled``."""
    if not no_smooth:
        return cfg
    return dataclasses.replace(cfg, smoother=dataclasses.replace(cfg.smoother, enabled=False))


def _summary(result: RunResult) -> None:
    counts = ", ".join(f"{t} {n}" for t, n in result.message_counts.items())
    typer.echo(f"wrote {result.output_path}")
    typer.echo(f"duration {result.duration:.3f} s; messages: {counts}")
    typer.echo(f"landmarks estimated: {result.landmarks}")
    if result.prepass is not None:
        pp = result.prepass
        bg = ", ".join(f"{c:.4f}" for c in pp.gyro_bias)
        ba = ", ".join(f"{c:.3f}" for c in pp.accel_bias)
        typer.echo(
            f"IMU biases from a prepass over {pp.elapsed:.1f} s: gyro [{bg}] rad/s, "
            f"accel [{ba}] m/s^2"
        )
    if result.estimator_notes:
        for note in result.estimator_notes:
            typer.echo(f"estimator: {note}")
    if result.frames_before_imu:
        typer.echo(f"skipped {result.frames_before_imu} landmark frames before the first IMU")
    for w in result.warnings:
        typer.echo(f"warning: {w}", err=True)
    _smoother_summary(result)
    if result.errors is None:
        typer.echo("no ground truth: no errors computed")
        return
    smoothed = result.smoothed.errors if result.smoothed is not None else None
    _error_lines("observer " if smoothed is not None else "", result.errors)
    if smoothed is not None:
        _error_lines("smoother ", smoothed)


def _smoother_summary(result: RunResult) -> None:
    s = result.smoothed
    if s is None:
        return
    if not s.converged:
        typer.echo("smoother: did not converge; only the observer's estimate is written")
        return
    typer.echo(
        f"smoother: {s.keyframes} keyframes, {s.detections} detections, {s.landmarks} landmarks; "
        f"cost {s.initial_cost:.6g} -> {s.final_cost:.6g} in {s.iterations} iterations "
        f"({s.solves} solve{'s' if s.solves > 1 else ''})"
    )
    if s.rests:
        typer.echo(
            f"smoother: {s.rests} rest{'s' if s.rests > 1 else ''} ({s.rest_seconds:.1f} s) "
            "held still (IMU and detections still within their noise)"
        )
    typer.echo(f"smoother: {FIT_LABEL}: detections {s.fit.detections:.2f}, IMU {s.fit.imu:.2f}")
    c = s.calibration
    if c.rotation_estimated:
        sig = ", ".join(f"{math.degrees(v):.3f}" for v in c.rotation_sigma)
        typer.echo(
            f"smoother: camera-IMU rotation correction {math.degrees(c.angle):.3f} deg "
            f"(sigma about x, y, z: {sig} deg)"
        )
    elif math.isfinite(c.rotation_statistic):
        typer.echo(
            "smoother: camera-IMU rotation held at the configured extrinsic: the correction "
            f"the data suggest ({math.degrees(c.tested_angle):.3f} deg) is not significant "
            f"(test statistic {c.rotation_statistic:.1f}; smoother.rotation_significance)"
        )
    if c.translation_estimated:
        t = ", ".join(f"{v * 1e3:.1f}" for v in c.translation)
        sig = ", ".join(f"{v * 1e3:.1f}" for v in c.translation_sigma)
        typer.echo(
            f"smoother: camera-IMU translation correction ({t}) mm (sigma {sig} mm, IMU axes)"
        )
    if c.time_offset_estimated:
        typer.echo(
            f"smoother: detection time offset {c.time_offset * 1e3:.3f} ms "
            f"(sigma {c.time_offset_sigma * 1e3:.3f} ms)"
        )


def _error_lines(who: str, e: ErrorSummary) -> None:
    f = e.final
    typer.echo(
        f"{who}final errors: reduced attitude {math.degrees(f.reduced_attitude):.3e} deg, "
        f"body velocity {f.body_velocity:.3e} m/s, "
        f"max relative landmark {f.max_landmark:.3e} m"
    )
    if not math.isnan(e.lyapunov_first):
        trend = "decreased" if f.lyapunov < e.lyapunov_first else "did not decrease"
        typer.echo(
            f"{who}Lyapunov value: L(0) = {e.lyapunov_first:.5g} at the first error, "
            f"{f.lyapunov:.3e} at the end: {trend} (it rose at {e.lyapunov_rises} of "
            f"{e.samples} samples)"
        )
    typer.echo(
        f"{who}RMS errors over {e.samples} samples: reduced attitude "
        f"{math.degrees(e.rms_reduced_attitude):.3f} deg, body velocity "
        f"{e.rms_body_velocity:.4f} m/s, relative landmark {e.rms_landmark:.4f} m"
    )
    if e.settled_samples >= max(2, e.samples // 10):  # a span worth an RMS of its own
        typer.echo(
            f"{who}RMS errors from {e.settled_after:g} s after the first error on "
            f"({e.settled_samples} samples): "
            f"reduced attitude {math.degrees(e.settled_rms_reduced_attitude):.3f} deg, body "
            f"velocity {e.settled_rms_body_velocity:.4f} m/s, relative landmark "
            f"{e.settled_rms_landmark:.4f} m"
        )


@app.command()
def run(
    log: Annotated[Path, typer.Argument(help="Input log: .mcap, .bag or a ROS 2 bag directory.")],
    output: Annotated[
        Path | None,
        typer.Option("-o", "--output", help="Output MCAP [default: <stem>.lislam.mcap]."),
    ] = None,
    config: Annotated[
        Path | None, typer.Option("-c", "--config", help="YAML configuration file.")
    ] = None,
    force: Annotated[bool, typer.Option("--force", help="Overwrite an existing output.")] = False,
    no_smooth: Annotated[
        bool,
        typer.Option(
            "--no-smooth", help="Skip the smoother (on by default when gtsam is installed)."
        ),
    ] = False,
) -> None:
    """Run the observer on a log (and the smoother after it); write estimates and errors to MCAP."""
    with _errors():
        cfg = _smoothing(load_config(config), no_smooth)
        _compile(cfg)
        with _progress(
            ("prepass (IMU biases)", "messages"),
            ("lislam run", "messages"),
        ) as bars:
            prepass_bar, run_bar = bars or (None, None)
            result = run_log(
                log, output, cfg, force=force, progress=run_bar, prepass_progress=prepass_bar
            )
    _summary(result)
    if cfg.smoother.enabled is None and not smoother_available():
        typer.echo(NO_SMOOTHER, err=True)
    if result.partial is not None:
        typer.echo(f"lislam: partial result: {result.output_path} is marked partial", err=True)
        raise typer.Exit(EXIT_PARTIAL)


@app.command(short_help="Topics, rates, frames; what lislam run would use.")
def inspect(
    log: Annotated[Path, typer.Argument(help="Input log (.mcap, .bag or a ROS 2 bag).")],
    config: Annotated[
        Path | None, typer.Option("-c", "--config", help="YAML configuration file.")
    ] = None,
) -> None:
    """Topics, rates, frames, and which topics lislam run would use and why."""
    with _errors():
        cfg = load_config(config)
        lines = format_inspection(inspect_log(log, cfg))
    for line in lines:
        typer.echo(line)


_OUTPUT_HELP = "Output log [default: <scenario>.mcap, .bag, or a bag directory]."
_FORMAT_HELP = f"Log format: {', '.join(FORMATS)}."
_DETECTIONS_HELP = (
    f"Detection message type: {', '.join(SIM_DETECTIONS)} (apriltag: apriltag_ros in ROS 1 "
    "bags, isaac_ros_apriltag_interfaces in ROS 2 logs; tf: tag transforms on /tf, "
    "tag36h11:N in ROS 2 logs, tag_N in ROS 1 bags; corners: pixel corners and camera_info, "
    "run with config detections.tag_size: 0.2)."
)
_OutputOption = Annotated[Path | None, typer.Option("-o", "--output", help=_OUTPUT_HELP)]
_FormatOption = Annotated[str, typer.Option("--format", help=_FORMAT_HELP)]
_DetectionsOption = Annotated[str, typer.Option("--detections", help=_DETECTIONS_HELP)]


def _write_sim(
    sim: Any, stem: str, output: Path | None, fmt: str, detections: str, force: bool
) -> None:
    with _errors():
        path = output if output is not None else default_log_name(stem, fmt)
        n = write_simulation(sim, path, force=force, fmt=fmt, detections=detections)
    typer.echo(f"wrote {path} ({n} messages)")


@simulate_app.command("paper", short_help="The paper's Section 5 scenario.")
def simulate_paper(
    output: _OutputOption = None,
    fmt: _FormatOption = "mcap",
    detections: _DetectionsOption = "lislam",
    force: Annotated[bool, typer.Option("--force", help="Overwrite an existing output.")] = False,
) -> None:
    """The paper's Section 5 scenario (five landmarks, circle, 500 Hz, 10 s)."""
    _write_sim(simulate(PaperScenario()), "paper", output, fmt, detections, force)


@simulate_app.command("figure8", short_help="A figure-eight flight: FOV, noise, biases.")
def simulate_figure8(
    ctx: typer.Context,
    output: _OutputOption = None,
    fmt: _FormatOption = "mcap",
    detections: _DetectionsOption = "lislam",
    duration: Annotated[float, typer.Option(help="Duration [s].")] = 30.0,
    seed: Annotated[int, typer.Option(help="Random seed (noise and landmark layout).")] = 0,
    landmarks: Annotated[int, typer.Option(help="Number of landmarks in the room.")] = 30,
    imu_rate: Annotated[float, typer.Option(help="IMU rate [Hz].")] = 200.0,
    frame_rate: Annotated[float, typer.Option(help="Landmark frame rate [Hz].")] = 20.0,
    gyro_noise: Annotated[float, typer.Option(help="Gyro noise std [rad/s].")] = 0.005,
    accel_noise: Annotated[float, typer.Option(help="Accelerometer noise std [m/s^2].")] = 0.05,
    landmark_noise: Annotated[float, typer.Option(help="Landmark noise std [m].")] = 0.01,
    gyro_bias: Annotated[
        tuple[float, float, float],
        typer.Option(
            metavar="X Y Z", help="Constant gyro bias [rad/s]: three numbers, spaces between."
        ),
    ] = (0.003, -0.002, 0.001),
    accel_bias: Annotated[
        tuple[float, float, float],
        typer.Option(
            metavar="X Y Z",
            help="Constant accelerometer bias [m/s^2]: three numbers, spaces between.",
        ),
    ] = (0.03, -0.02, 0.05),
    fov: Annotated[float, typer.Option(help="Camera field of view (full cone) [deg].")] = 100.0,
    max_range: Annotated[float, typer.Option(help="Camera range [m].")] = 8.0,
    frame_jitter: Annotated[
        float, typer.Option(help="Frame stamps shifted uniformly in +-jitter [s].")
    ] = 0.0,
    camera_pan: Annotated[
        float,
        typer.Option(
            help="Camera on a pan joint about the body z axis, amplitude [deg] (its pose on "
            "/tf); 0: a fixed camera."
        ),
    ] = 0.0,
    camera_pan_rate: Annotated[float, typer.Option(help="Pan frequency [Hz].")] = 0.2,
    scenario_file: Annotated[
        Path | None,
        typer.Option(
            "--scenario",
            help="YAML with any Figure8Scenario field (room, amplitude, camera_offset, ...); "
            "options given on the command line win.",
        ),
    ] = None,
    force: Annotated[bool, typer.Option("--force", help="Overwrite an existing output.")] = False,
) -> None:
    """A figure-eight flight in a room: field of view, noise, biases, 200/20 Hz."""
    flags: dict[str, Any] = {
        "duration": duration,
        "seed": seed,
        "n_landmarks": landmarks,
        "imu_rate": imu_rate,
        "frame_rate": frame_rate,
        "gyro_noise": gyro_noise,
        "accel_noise": accel_noise,
        "landmark_noise": landmark_noise,
        "gyro_bias": gyro_bias,
        "accel_bias": accel_bias,
        "fov": fov,
        "max_range": max_range,
        "frame_jitter": frame_jitter,
        "camera_pan": camera_pan,
        "camera_pan_rate": camera_pan_rate,
    }
    names = {"n_landmarks": "landmarks"}
    with _errors():
        if scenario_file is None:
            scenario = Figure8Scenario(**flags)
        else:
            base = figure8_from_mapping(_yaml_mapping(scenario_file), Figure8Scenario())
            given = {k: v for k, v in flags.items() if _on_command_line(ctx, names.get(k, k))}
            scenario = dataclasses.replace(base, **given)
    _write_sim(simulate(scenario), "figure8", output, fmt, detections, force)


@simulate_app.command("euroc", short_help="Real EuRoC IMU and truth, synthetic landmarks.")
def simulate_euroc(
    imu: Annotated[Path, typer.Option("--imu", help="EuRoC imu0.csv (real IMU samples).")],
    groundtruth: Annotated[
        Path, typer.Option("--groundtruth", help="EuRoC groundtruth.csv (pose, velocity).")
    ],
    camera: Annotated[
        Path | None,
        typer.Option("--camera", help="EuRoC cam0_sensor.yaml (T_BS, intrinsics)."),
    ] = None,
    output: _OutputOption = None,
    fmt: _FormatOption = "mcap",
    detections: _DetectionsOption = "lislam",
    seed: Annotated[int, typer.Option(help="Random seed (landmark layout, noise).")] = 0,
    landmarks: Annotated[int, typer.Option(help="Number of landmarks in the room.")] = 40,
    frame_rate: Annotated[float, typer.Option(help="Landmark frame rate [Hz].")] = 20.0,
    max_range: Annotated[float, typer.Option(help="Camera range [m].")] = 6.0,
    landmark_noise: Annotated[float, typer.Option(help="Landmark noise std [m].")] = 0.01,
    fov: Annotated[
        float | None,
        typer.Option(help="Field of view (full cone) [deg]; default: the camera's frustum."),
    ] = None,
    rotation_error: Annotated[
        tuple[float, float, float],
        typer.Option(
            metavar="X Y Z",
            help="True camera rotation T_BS exp(e) for the rotation vector e [deg]: three "
            "numbers, spaces between; /tf_static keeps T_BS.",
        ),
    ] = (0.0, 0.0, 0.0),
    blackout: Annotated[
        list[str] | None,
        typer.Option(
            metavar="START:END",
            help="[s after the first IMU sample]: no detection in that span (repeatable).",
        ),
    ] = None,
    force: Annotated[bool, typer.Option("--force", help="Overwrite an existing output.")] = False,
) -> None:
    """Semi-real log: real EuRoC IMU and ground truth, synthetic landmark detections."""
    with _errors():
        scenario = EurocScenario(
            rotation_error=tuple(math.radians(c) for c in rotation_error),  # type: ignore[arg-type]
            blackouts=tuple(_span(b) for b in blackout or ()),
            imu=imu,
            groundtruth=groundtruth,
            camera=camera,
            seed=seed,
            n_landmarks=landmarks,
            frame_rate=frame_rate,
            max_range=max_range,
            landmark_noise=landmark_noise,
            fov=fov,
        )
        sim = load_euroc(scenario)
    _write_sim(sim, "euroc", output, fmt, detections, force)


def _span(text: str) -> tuple[float, float]:
    """``START:END`` in seconds."""
    try:
        a, b = (float(v) for v in text.split(":"))
    except ValueError:
        raise ConfigError(f"--blackout must be START:END in seconds, got {text!r}") from None
    return a, b


def _dev_command(name: str, help_text: str) -> None:
    """``lislam simulate NAME``: one case of the development set (``sim.devset``)."""

    def command(
        output: _OutputOption = None,
        fmt: _FormatOption = "mcap",
        detections: _DetectionsOption = "lislam",
        seed: Annotated[int, typer.Option(help="Random seed (noise, biases, landmarks).")] = 0,
        duration: Annotated[
            float | None, typer.Option(help="Duration [s]; default: the case's.")
        ] = None,
        force: Annotated[
            bool, typer.Option("--force", help="Overwrite an existing output.")
        ] = False,
    ) -> None:
        with _errors():
            sim = simulate_dev(dev_case(name, seed, duration))
        _write_sim(sim, name, output, fmt, detections, force)

    command.__doc__ = f"Development set: {help_text}."
    simulate_app.command(name, short_help=help_text)(command)


for _name, _help in {**DEV_CASES, **HOLDOUT_CASES}.items():
    _dev_command(_name, _help)


_ALIGN_HELP = "Alignment of the estimate for the aligned errors and figures."
_ALIGN_FROM_HELP = (
    "Fit the least-squares alignments on pose pairs from this time [s] on, or 'converged' "
    "(from when the base-space errors have converged)."
)


def _settings(align: AlignmentMethod, align_from: str) -> EvaluationSettings:
    if align_from == "converged":
        return EvaluationSettings(alignment=align, align_from="converged")
    try:
        start = float(align_from)
    except ValueError:
        raise ConfigError(
            f"--align-from must be a time in seconds or 'converged', got {align_from!r}"
        ) from None
    return EvaluationSettings(alignment=align, align_from=start)


@app.command(short_help="Estimate and truth as TUM files (for evo).")
def export(
    output: Annotated[Path, typer.Argument(help="Output of lislam run (.mcap).")],
    directory: Annotated[
        Path | None,
        typer.Option("-o", "--output-dir", help="Directory [default: beside the output]."),
    ] = None,
    force: Annotated[bool, typer.Option("--force", help="Overwrite existing files.")] = False,
) -> None:
    """Write the estimate and the truth as TUM trajectory files (for evo)."""
    with _errors():
        result = export_tum(read_run(output), directory, force=force)
    typer.echo(f"wrote {result.estimate} ({result.poses} poses)")
    if result.truth is not None:
        typer.echo(f"wrote {result.truth} ({result.poses} poses, same stamps)")
    if result.smoothed is not None:
        typer.echo(f"wrote {result.smoothed} ({result.smoothed_poses} poses, the smoother's)")


@app.command(short_help="HTML report, figures and metrics.json of a run.")
def report(
    output: Annotated[Path, typer.Argument(help="Output of lislam run (.mcap).")],
    directory: Annotated[
        Path | None,
        typer.Option("-o", "--output-dir", help="Report directory [default: <stem>.report]."),
    ] = None,
    align: Annotated[
        AlignmentMethod, typer.Option("--align", help=_ALIGN_HELP)
    ] = AlignmentMethod.FOUR_DOF,
    align_from: Annotated[str, typer.Option("--align-from", help=_ALIGN_FROM_HELP)] = "0",
    force: Annotated[bool, typer.Option("--force", help="Replace an existing report.")] = False,
) -> None:
    """Write an HTML report, its figures and metrics.json for an output."""
    with _errors():
        result, evaluation = make_report(
            output, directory, _settings(align, align_from), force=force
        )
    typer.echo(f"wrote {result.directory}/index.html ({len(result.files)} files)")
    chosen = evaluation.ate.get(align)
    if chosen is not None:
        who = "observer " if evaluation.smoothed_ate else ""
        typer.echo(
            f"{who}ATE ({align.value} alignment): RMSE {chosen.rmse:.4g} m "
            f"over {chosen.count} poses"
        )
    smoothed = evaluation.smoothed_ate.get(align)
    if smoothed is not None:
        typer.echo(
            f"smoother ATE ({align.value} alignment): RMSE {smoothed.rmse:.4g} m "
            f"over {smoothed.count} poses"
        )


@app.command()
def batch(
    source: Annotated[str, typer.Argument(help="Directory of logs, or a glob pattern.")],
    results: Annotated[Path, typer.Option("-o", "--output", help="Results directory.")],
    jobs: Annotated[
        int | None, typer.Option("-j", "--jobs", min=1, help="Parallel jobs [default: CPUs].")
    ] = None,
    config: Annotated[
        Path | None, typer.Option("-c", "--config", help="YAML configuration for every run.")
    ] = None,
    executor: Annotated[
        str, typer.Option("--executor", help="process (local workers) or dask.")
    ] = "process",
    scheduler: Annotated[
        str | None, typer.Option("--scheduler", help="Dask scheduler address (tcp://host:port).")
    ] = None,
    align: Annotated[
        AlignmentMethod, typer.Option("--align", help=_ALIGN_HELP)
    ] = AlignmentMethod.FOUR_DOF,
    align_from: Annotated[str, typer.Option("--align-from", help=_ALIGN_FROM_HELP)] = "0",
    force: Annotated[bool, typer.Option("--force", help="Overwrite earlier results.")] = False,
    no_smooth: Annotated[
        bool, typer.Option("--no-smooth", help="Skip the smoother in every run.")
    ] = False,
) -> None:
    """Run and report many logs in parallel; summarise them."""
    with _errors():
        cfg = _smoothing(load_config(config), no_smooth)
        settings = _settings(align, align_from)
        _compile(cfg)
        with _progress(("lislam batch", "logs"), ("  inside the logs", "messages")) as bars:
            logs_bar, messages_bar = bars or (None, None)
            result = run_batch(
                source,
                results,
                cfg,
                settings,
                jobs=jobs,
                executor=executor,
                scheduler=scheduler,
                force=force,
                progress=logs_bar,
                messages=messages_bar,
            )
    for o in result.outcomes:
        if not o.ok:
            typer.echo(f"lislam: failed: {o.error}", err=True)
        elif o.partial:
            typer.echo(f"lislam: partial: {o.job.log}: {o.partial}", err=True)
    total = len(result.outcomes)
    partial = f" ({result.partial} partial)" if result.partial else ""
    typer.echo(
        f"{total - result.failed} of {total} logs succeeded{partial}; see {result.index_html}"
    )
    if result.failed:
        raise typer.Exit(EXIT_SOME_FAILED)
    if result.partial:
        raise typer.Exit(EXIT_PARTIAL)


def _on_command_line(ctx: typer.Context, name: str) -> bool:
    """Whether option ``name`` was given on the command line (not its default)."""
    source = ctx.get_parameter_source(name)
    return source is not None and source.name == "COMMANDLINE"


def _yaml_mapping(path: Path) -> dict[str, object]:
    """A YAML file that must hold a mapping (``ConfigError`` naming the file otherwise)."""
    try:
        data = yaml.safe_load(Path(path).read_text(encoding="utf-8"))
    except yaml.YAMLError as err:
        raise ConfigError(f"{path}: not valid YAML: {yaml_problem(err)}") from err
    except (OSError, UnicodeDecodeError) as err:
        raise ConfigError(f"{path}: cannot read YAML: {err}") from err
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: a scenario file must be a YAML mapping")
    try:
        figure8_from_mapping(data, Figure8Scenario())
    except ConfigError as err:
        raise ConfigError(f"{path}: {err}") from err
    return data


def main() -> None:
    """Console-script entry point; unexpected exceptions exit 70 with one line."""
    try:
        app()
    except SystemExit:
        raise
    except Exception as err:
        if "--debug" in sys.argv:
            typer.echo(traceback.format_exc().rstrip(), err=True)
        typer.echo(f"lislam: internal error: {type(err).__name__}: {err}", err=True)
        sys.exit(EXIT_INTERNAL)
