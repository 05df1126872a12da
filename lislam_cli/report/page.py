"""``lislam report``: one HTML page (self-contained), the figures and ``metrics.json``.

The directory (default ``<output stem>.report`` beside the output) holds

* ``index.html``: run information, metrics table, figures inline as base64 PNG, the
  topics, the configuration; no script, no external resource (a Content-Security-Policy
  forbids any), so it opens offline;
* ``<figure>.png`` and ``<figure>.svg`` for each figure (``report/figures.py``);
* ``metrics.json``: the numbers of the table and more (``evaluation.metrics.Evaluation.as_dict``).

Every string that comes from the log (topic names and types, metadata, configuration)
is HTML-escaped. The same input gives byte-identical files (no clock, fixed styles).
The directory is written under a temporary name and renamed when complete.
"""

from __future__ import annotations

import base64
import html
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from lislam_cli.core.atomic import atomic_directory, check_writable
from lislam_cli.errors import OutputError
from lislam_cli.evaluation.alignment import AlignmentMethod
from lislam_cli.evaluation.metrics import Evaluation, EvaluationSettings, Stats, evaluate
from lislam_cli.evaluation.output import RunData, read_run
from lislam_cli.evaluation.smoother_record import SmootherRecord
from lislam_cli.report.figures import RenderedFigure, draw_figures, require_matplotlib
from lislam_cli.smoother.fit import LABEL as FIT_LABEL
from lislam_cli.version import __version__

__all__ = ["ReportResult", "default_report_dir", "make_report", "metrics_document", "render_report"]

_METHOD_NAMES = {
    AlignmentMethod.FOUR_DOF: "4-DoF (rotation about gravity + translation)",
    AlignmentMethod.PAPER: "paper (Section 5, from the final error)",
    AlignmentMethod.SE3: "SE(3) Umeyama",
    AlignmentMethod.SIM3: "Sim(3) Umeyama",
}
_CONVERGENCE_NAMES = {
    "reduced_attitude": ("reduced attitude error", "deg", math.degrees),
    "body_velocity": ("body velocity error", "m/s", float),
    "landmark": ("largest relative landmark error", "m", float),
    "position": ("aligned position error", "m", float),
    "innovation": ("mean innovation norm", "m", float),
}
_CSS = """
body { font-family: sans-serif; margin: 2em auto; max-width: 70em; color: #222; }
h1 { font-size: 1.6em; } h2 { font-size: 1.25em; border-bottom: 1px solid #ccc; }
table { border-collapse: collapse; margin: 0.5em 0 1em; }
th, td { border: 1px solid #ccc; padding: 0.2em 0.6em; text-align: left; }
td.num { text-align: right; font-variant-numeric: tabular-nums; }
th { background: #f3f3f3; }
figure { margin: 1em 0; } figure img { max-width: 100%; height: auto; }
figcaption { font-size: 0.9em; color: #444; }
pre { background: #f6f6f6; padding: 0.8em; overflow-x: auto; }
code { font-size: 0.95em; }
"""
_CSP = "default-src 'none'; img-src data:; style-src 'unsafe-inline'"


@dataclass(frozen=True)
class ReportResult:
    """The report directory and the names of the files in it."""

    directory: Path
    files: tuple[str, ...]
    figures: tuple[str, ...]


def default_report_dir(output: Path) -> Path:
    """``<name without .mcap>.report`` beside the output file."""
    output = Path(output)
    return output.with_name(f"{output.name.removesuffix('.mcap')}.report")


# -- metrics.json -------------------------------------------------------------------------


def _clean(value: Any) -> Any:
    """JSON values with NaN and infinities as ``null``."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    return value


def metrics_document(run: RunData, ev: Evaluation) -> dict[str, Any]:
    """The content of ``metrics.json``."""
    document: dict[str, Any] = _clean(
        {
            "lislam_version": __version__,
            "run": {
                "output": run.path.name,
                "lislam_version": run.info.version,
                "input": run.info.input_name,
                "input_sha256": run.info.input_sha256,
                "duration": run.duration,
                "estimates": len(run.estimate),
                "ground_truth_topic": run.truth_topic,
                "gravity": run.info.gravity.vector.tolist(),
            },
            **ev.as_dict(),
            **({"smoother": run.info.smoother.as_dict()} if run.info.smoother else {}),
        }
    )
    return document


# -- HTML ---------------------------------------------------------------------------------


def _e(text: object) -> str:
    return html.escape(str(text), quote=True)


def _num(value: float | None, scale: Any = float) -> str:
    if value is None or not math.isfinite(value):
        return "n/a"
    return f"{scale(value):.4g}"


def _table(head: list[str], rows: list[list[str]], numeric_from: int = 1) -> str:
    out = ["<table>"]
    if head:
        out.append("<tr>" + "".join(f"<th>{h}</th>" for h in head) + "</tr>")
    for row in rows:
        cells = [
            f'<td class="num">{c}</td>' if k >= numeric_from else f"<td>{c}</td>"
            for k, c in enumerate(row)
        ]
        out.append("<tr>" + "".join(cells) + "</tr>")
    out.append("</table>")
    return "\n".join(out)


def _stats_row(label: str, s: Stats | None, scale: Any = float) -> list[str]:
    if s is None:
        return [label, "n/a", "n/a", "n/a", "n/a", "n/a"]
    return [
        label,
        _num(s.rmse, scale),
        _num(s.mean, scale),
        _num(s.median, scale),
        _num(s.max, scale),
        str(s.count),
    ]


_STATS_HEAD = ["", "RMSE", "mean", "median", "max", "count"]


def _metrics_html(run: RunData, ev: Evaluation) -> str:
    parts: list[str] = []
    # with the smoother: a row each (observer, smoother) per alignment
    who = "observer, " if ev.smoothed_ate else ""
    if ev.ate:
        rows = [_stats_row(who + _METHOD_NAMES[m], s) for m, s in ev.ate.items()]
        rows += [_stats_row("smoother, " + _METHOD_NAMES[m], s) for m, s in ev.smoothed_ate.items()]
        parts += ["<h3>Absolute trajectory error [m]</h3>", _table(_STATS_HEAD, rows)]
    if ev.map_error:
        rows = [_stats_row(who + _METHOD_NAMES[m], s) for m, s in ev.map_error.items()]
        rows += [
            _stats_row("smoother, " + _METHOD_NAMES[m], s) for m, s in ev.smoothed_map_error.items()
        ]
        for name, shape in ((who, ev.map_shape), ("smoother, ", ev.smoothed_map_shape)):
            if shape is not None:
                rows.append(_stats_row(name + "the map aligned on itself (4-DoF)", shape))
        parts += ["<h3>Final map error after alignment [m]</h3>", _table(_STATS_HEAD, rows)]
    if ev.rpe:
        rows = []
        for r in ev.rpe:
            unit = "m" if r.kind == "distance" else "s"
            rows.append(_stats_row(f"translation [m], Δ = {r.delta:g} {unit}", r.translation))
            rows.append(
                _stats_row(f"rotation [deg], Δ = {r.delta:g} {unit}", r.rotation, math.degrees)
            )
        parts += ["<h3>Relative pose error (all pairs)</h3>", _table(_STATS_HEAD, rows)]
    if ev.convergence:
        th = vars(ev.settings.thresholds)
        rows = []
        for key, value in ev.convergence.items():
            name, unit, scale = _CONVERGENCE_NAMES[key]
            below = f"{_num(th[key], scale)} {unit}"
            rows.append([name, below, "not converged" if value is None else f"{value:.3f} s"])
        parts += [
            "<h3>Convergence time (first time after which the error stays below)</h3>",
            _table(["error", "threshold", "time"], rows),
        ]
    if ev.final:
        f = ev.final
        rows = [
            ["time [s]", _num(f["time"])],
            ["reduced attitude error [deg]", _num(f["reduced_attitude"], math.degrees)],
            ["body velocity error [m/s]", _num(f["body_velocity"])],
            ["largest relative landmark error [m]", _num(f["max_landmark"])],
            ["Lyapunov value", _num(f["lyapunov"])],
            [
                "roll, pitch of R_E = R R̂ᵀ [deg] (tilt error)",
                ", ".join(_num(f[k], math.degrees) for k in ("roll", "pitch")),
            ],
            [
                "yaw of R_E [deg]: the rotation about gravity no log can observe, "
                "not an error (the alignments above remove it)",
                _num(f["yaw"], math.degrees),
            ],
        ]
        parts += [
            "<h3>Final base-space errors (unaligned: LI-SLAM's invariant errors)</h3>",
            _table(["", "value"], rows),
        ]
    if ev.innovation is not None:
        parts += [
            "<h3>Innovation norms [m]</h3>",
            _table(_STATS_HEAD, [_stats_row("all landmarks, all frames", ev.innovation)]),
        ]
    if not parts:
        parts.append("<p>No ground truth and no innovation topic: no metrics.</p>")
    return "\n".join(parts)


def _info_html(run: RunData, ev: Evaluation) -> str:
    info = run.info
    g = ", ".join(f"{c:g}" for c in info.gravity.vector)
    alignment = (
        _METHOD_NAMES[ev.settings.alignment]
        if ev.alignment is not None
        else "none (no ground truth)"
    )
    rows = [
        ["input", f"<code>{_e(info.input_name)}</code>"],
        ["input SHA-256", f"<code>{_e(info.input_sha256)}</code>"],
        ["output", f"<code>{_e(run.path.name)}</code>"],
        ["written by", f"lislam {_e(info.version)}"],
        ["report by", f"lislam {_e(__version__)}"],
        ["duration", f"{run.duration:.3f} s, {len(run.estimate)} estimates"],
        ["ground truth", f"<code>{_e(run.truth_topic)}</code>" if run.truth_topic else "none"],
        ["gravity (world frame)", f"({g}) m/s²"],
        ["IMU topic", f"<code>{_e(info.imu_topic)}</code>"],
        ["landmark topic", f"<code>{_e(info.landmark_topic)}</code>"],
        [
            "alignment of figures",
            alignment + (f", fitted from t = {ev.align_start:.3f} s" if ev.align_start else ""),
        ],
    ]
    return _table([], rows, numeric_from=99)


def _fixed(value: float, digits: int) -> str:
    return f"{value:.{digits}f}" if math.isfinite(value) else "n/a"


def _triple(values: tuple[float, float, float], digits: int) -> str:
    return ", ".join(_fixed(v, digits) for v in values)


def _smoother_html(r: SmootherRecord) -> str:
    """The smoother's solve, calibration (with standard deviations) and residuals."""
    if not r.converged:
        why = _e(r.reason)
        return f"<p>The smoother did not converge ({why}): the observer's outputs only.</p>"
    solve = f"{r.solves} solves, {r.iterations} iterations, final cost {r.final_cost:.6g}"
    rows = [["solve", solve]]
    if r.rotation_deg is not None and r.rotation_sigma_deg is not None:
        sig = _triple(r.rotation_sigma_deg, 3)
        rows.append(["camera-IMU rotation correction",
                     f"{r.rotation_deg:.3f}° (sigma about x, y, z: {sig}°)"])  # fmt: skip
    elif r.rotation_held_deg is not None:
        held = (f"held: the {r.rotation_held_deg:.3f}° the data suggest is not significant "
                f"(test statistic {r.rotation_statistic:.1f})")  # fmt: skip
        rows.append(["camera-IMU rotation", held])
    if r.translation_mm is not None and r.translation_sigma_mm is not None:
        t, sig = _triple(r.translation_mm, 1), _triple(r.translation_sigma_mm, 1)
        rows.append(["camera-IMU translation correction", f"({t}) mm (sigma {sig} mm)"])
    if r.time_offset_ms is not None and r.time_offset_sigma_ms is not None:
        dt, sig_dt = f"{r.time_offset_ms:.3f}", f"{r.time_offset_sigma_ms:.3f}"
        rows.append(["detection time offset", f"{dt} ms (sigma {sig_dt} ms)"])
    rows.append(["rests held still", f"{r.rests} ({r.rest_seconds:.1f} s)"])
    det, imu = _fixed(r.residual_scale_detections, 2), _fixed(r.residual_scale_imu, 2)
    rows.append([FIT_LABEL, f"detections {det}, IMU {imu}"])
    return _table([], rows, numeric_from=99)


def _figure_html(fig: RenderedFigure, ev: Evaluation) -> str:
    data = base64.b64encode(fig.png).decode("ascii")
    caption = fig.caption
    if fig.name in ("trajectory", "errors_inertial") and ev.alignment is not None:
        caption += f" Alignment: {_METHOD_NAMES[ev.settings.alignment]}."
    return (
        f'<figure id="{fig.name}">\n'
        f'<img src="data:image/png;base64,{data}" width="{fig.width}" height="{fig.height}" '
        f'alt="{_e(fig.title)}">\n'
        f"<figcaption>{_e(caption)} Files: <code>{fig.name}.png</code>, "
        f"<code>{fig.name}.svg</code>.</figcaption>\n</figure>"
    )


def _page(run: RunData, ev: Evaluation, figures: list[RenderedFigure]) -> str:
    topics = _table(
        ["topic", "type", "messages"],
        [
            [f"<code>{_e(t.name)}</code>", f"<code>{_e(t.msgtype)}</code>", str(t.count)]
            for t in run.topics
        ],
        numeric_from=2,
    )
    body = [
        "<h1>lislam report: <code>" + _e(run.info.input_name or run.path.name) + "</code></h1>",
        _info_html(run, ev),
        "<h2>Metrics</h2>",
        _metrics_html(run, ev),
    ]
    if run.info.smoother is not None:
        body += ["<h2>Smoother</h2>", _smoother_html(run.info.smoother)]
    titles = {f.name: f.title for f in figures}
    for fig in figures:
        body += [f"<h2>{_e(titles[fig.name])}</h2>", _figure_html(fig, ev)]
    if run.innovation is None:
        body += [
            "<h2>Innovations</h2>",
            "<p>This output has no <code>/lislam/innovation</code> topic, so there are no "
            "innovation norms.</p>",
        ]
    if run.errors is None:
        body += [
            "<p>No <code>/lislam/errors</code> topic (it needs ground-truth pose and "
            "velocity), so there are no base-space errors.</p>"
        ]
    if ev.notes:
        body += ["<h2>Notes</h2>", "<ul>", *(f"<li>{_e(n)}</li>" for n in ev.notes), "</ul>"]
    body += ["<h2>Topics of the output</h2>", topics]
    body += ["<h2>Configuration</h2>", f"<pre>{_e(run.info.config_yaml)}</pre>"]
    title = _e(f"lislam report: {run.info.input_name or run.path.name}")
    return (
        '<!DOCTYPE html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n'
        f'<meta http-equiv="Content-Security-Policy" content="{_CSP}">\n'
        '<meta name="viewport" content="width=device-width, initial-scale=1">\n'
        f"<title>{title}</title>\n<style>{_CSS}</style>\n</head>\n<body>\n"
        + "\n".join(body)
        + "\n</body>\n</html>\n"
    )


# -- files --------------------------------------------------------------------------------


def render_report(
    run: RunData, evaluation: Evaluation, directory: Path, *, force: bool = False
) -> ReportResult:
    """Write the report of ``run`` into ``directory`` (replaced only with ``force``)."""
    directory = Path(directory)
    check_writable(directory, force=force, directory=True)
    figures = draw_figures(run, evaluation)
    document = json.dumps(metrics_document(run, evaluation), indent=2, sort_keys=True) + "\n"
    files: dict[str, bytes] = {
        "index.html": _page(run, evaluation, figures).encode("utf-8"),
        "metrics.json": document.encode("utf-8"),
    }
    for fig in figures:
        files[f"{fig.name}.png"] = fig.png
        files[f"{fig.name}.svg"] = fig.svg
    with atomic_directory(directory, force=force) as tmp:
        for name, data in sorted(files.items()):
            try:
                (tmp / name).write_bytes(data)
            except OSError as err:
                raise OutputError(f"{directory}: cannot write {name}: {err.strerror}") from err
    return ReportResult(directory, tuple(sorted(files)), tuple(f.name for f in figures))


def make_report(
    output: Path,
    directory: Path | None = None,
    settings: EvaluationSettings | None = None,
    *,
    force: bool = False,
) -> tuple[ReportResult, Evaluation]:
    """Read a ``lislam run`` output, evaluate it and write its report."""
    require_matplotlib()
    run = read_run(Path(output))
    evaluation = evaluate(run, settings)
    target = Path(directory) if directory is not None else default_report_dir(Path(output))
    return render_report(run, evaluation, target, force=force), evaluation
