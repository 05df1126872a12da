"""``lislam batch``: run, evaluate and report many logs in parallel; summarise them.

Every log found (``discover``) becomes a job: ``lislam run`` into
``RESULTS/<name>.lislam.mcap``, then ``lislam report`` into ``RESULTS/<name>.report/``.
Jobs run in worker processes (``concurrent.futures.ProcessPoolExecutor``, spawned), or on
a Dask distributed cluster (``executor="dask"``, the optional extra ``dask``; workers
must see the same paths, e.g. a shared file system, and have lislam installed). A job
never raises: a failing log is an outcome with its one-line error, and the others go on.
At the end ``RESULTS/summary.csv`` (one row per log) and ``RESULTS/index.html`` (linking
each report) are written. Both are deterministic: rows in log order, no clock.
"""

from __future__ import annotations

import csv
import glob
import html
import io
import math
import multiprocessing
import os
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, Executor, Future, ProcessPoolExecutor, wait
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from urllib.parse import quote

from lislam_cli.config.runconfig import RunConfig
from lislam_cli.core.atomic import write_atomic
from lislam_cli.errors import ConfigError, LislamError, LogError, ObserverError, OutputError
from lislam_cli.evaluation.alignment import AlignmentMethod
from lislam_cli.evaluation.metrics import Evaluation, EvaluationSettings
from lislam_cli.report.figures import require_matplotlib
from lislam_cli.report.page import make_report
from lislam_cli.run.pipeline import RunResult, run_log

__all__ = [
    "SUMMARY_COLUMNS",
    "BatchJob",
    "BatchOutcome",
    "BatchResult",
    "discover",
    "plan_jobs",
    "run_batch",
    "run_job",
]

ProgressCallback = Callable[[int, int], None]

SUMMARY_COLUMNS = (
    "log",
    "status",
    "error_kind",
    "error",
    "output",
    "report",
    "duration_s",
    "imu_messages",
    "landmark_frames",
    "landmarks",
    "ate_rmse_4dof_m",
    "ate_rmse_paper_m",
    "ate_rmse_se3_m",
    "ate_rmse_sim3_m",
    "rpe_translation_rmse_m",
    "map_error_rmse_m",
    "map_shape_rmse_m",
    "final_reduced_attitude_rad",
    "final_body_velocity_mps",
    "final_max_landmark_m",
    "convergence_time_s",
    "innovation_rmse_m",
    "smoother",
    "smoothed_ate_rmse_4dof_m",
    "smoothed_map_error_rmse_m",
    "smoothed_map_shape_rmse_m",
    "smoother_rotation_deg",
    "smoother_time_offset_ms",
    "smoother_residual_scale_detections",
    "smoother_residual_scale_imu",
)
_LOG_SUFFIXES = (".mcap", ".bag")


@dataclass(frozen=True)
class BatchJob:
    """One log to run and report."""

    log: Path
    name: str
    output: Path
    report: Path
    config: RunConfig
    settings: EvaluationSettings
    force: bool


@dataclass(frozen=True)
class BatchOutcome:
    """What became of a job: ``error_kind`` is ``""`` on success, else ``config``,
    ``log``, ``output`` or ``internal``; ``values`` are the summary's metric columns."""

    job: BatchJob
    error_kind: str = ""
    error: str = ""
    values: dict[str, str] = field(default_factory=dict)
    partial: str = ""  # why a damaged log was read only in part ("" if whole)

    @property
    def ok(self) -> bool:
        return not self.error_kind

    @property
    def status(self) -> str:
        """``ok``, ``partial`` (a damaged log, read up to the damage) or ``failed``."""
        if not self.ok:
            return "failed"
        return "partial" if self.partial else "ok"


@dataclass(frozen=True)
class BatchResult:
    """All outcomes, in the order of the logs, and the summary files."""

    outcomes: tuple[BatchOutcome, ...]
    summary_csv: Path
    index_html: Path

    @property
    def failed(self) -> int:
        return sum(not o.ok for o in self.outcomes)

    @property
    def partial(self) -> int:
        return sum(o.status == "partial" for o in self.outcomes)


# -- finding logs and naming results -------------------------------------------------------


def _is_bag_dir(path: Path) -> bool:
    return path.is_dir() and (path / "metadata.yaml").is_file()


def _is_log_file(path: Path) -> bool:
    return (
        path.is_file()
        and path.suffix in _LOG_SUFFIXES
        and not path.name.endswith(".lislam.mcap")
        and not path.name.startswith(".")
    )


def discover(source: str, exclude: Path | None = None) -> list[Path]:
    """The logs of a directory (searched recursively) or of a glob pattern, sorted.

    Logs are ``.mcap`` and ``.bag`` files and ROS 2 bag directories (with
    ``metadata.yaml``); lislam outputs (``*.lislam.mcap``), files inside bag directories
    and anything under ``exclude`` (the results directory) are skipped.
    """
    root = Path(source)
    if root.is_dir() and not _is_bag_dir(root):
        candidates: Iterable[Path] = root.rglob("*")
    else:
        candidates = (Path(p) for p in glob.glob(source, recursive=True))
    excluded = exclude.resolve() if exclude is not None else None
    bags: list[Path] = []
    files: list[Path] = []
    for path in candidates:
        resolved = path.resolve()
        if excluded is not None and (resolved == excluded or excluded in resolved.parents):
            continue
        if _is_bag_dir(path):
            bags.append(path)
        elif _is_log_file(path):
            files.append(path)
    bag_roots = [b.resolve() for b in bags]
    files = [f for f in files if not any(b in f.resolve().parents for b in bag_roots)]
    return sorted({p.resolve(): p for p in [*bags, *files]}.values(), key=str)


def _names(logs: list[Path]) -> list[str]:
    """Unique result names: the path relative to the logs' common directory, ``/`` as
    ``__``, without the suffix (with it, as ``_suffix``, where that would collide)."""
    if not logs:
        return []
    resolved = [p.resolve() for p in logs]
    base = Path(os.path.commonpath([str(p.parent) for p in resolved]))
    rel = [p.relative_to(base) for p in resolved]
    plain = ["__".join(r.with_suffix("").parts) for r in rel]
    counts: dict[str, int] = {}
    for name in plain:
        counts[name] = counts.get(name, 0) + 1
    return [
        "__".join(r.parts).replace(".", "_") if counts[n] > 1 else n
        for r, n in zip(rel, plain, strict=True)
    ]


def plan_jobs(
    logs: list[Path],
    results: Path,
    config: RunConfig,
    settings: EvaluationSettings,
    *,
    force: bool,
) -> list[BatchJob]:
    """One job per log, results named by :func:`_names`."""
    results = Path(results).resolve()
    return [
        BatchJob(
            log=log.resolve(),
            name=name,
            output=results / f"{name}.lislam.mcap",
            report=results / f"{name}.report",
            config=config,
            settings=settings,
            force=force,
        )
        for log, name in zip(logs, _names(logs), strict=True)
    ]


# -- one job ------------------------------------------------------------------------------


def _fmt(value: float | None) -> str:
    return "" if value is None else repr(float(value))


def _values(run: RunResult, ev: Evaluation) -> dict[str, str]:
    counts = run.message_counts
    out = {
        "duration_s": _fmt(run.duration),
        "imu_messages": str(counts.get(run.topics.imu, 0)),
        "landmark_frames": str(counts.get(run.topics.landmarks, 0)),
        "landmarks": str(run.landmarks),
    }
    for method, stats in ev.ate.items():
        out[f"ate_rmse_{method.value}_m"] = _fmt(stats.rmse)
    if ev.rpe and ev.rpe[0].translation is not None:
        out["rpe_translation_rmse_m"] = _fmt(ev.rpe[0].translation.rmse)
    chosen = ev.map_error.get(ev.settings.alignment)
    if chosen is not None:
        out["map_error_rmse_m"] = _fmt(chosen.rmse)
    if ev.map_shape is not None:
        out["map_shape_rmse_m"] = _fmt(ev.map_shape.rmse)
    if ev.final:
        out["final_reduced_attitude_rad"] = _fmt(ev.final["reduced_attitude"])
        out["final_body_velocity_mps"] = _fmt(ev.final["body_velocity"])
        out["final_max_landmark_m"] = _fmt(ev.final["max_landmark"])
    base = [
        ev.convergence[k]
        for k in ("reduced_attitude", "body_velocity", "landmark")
        if k in ev.convergence
    ]
    converged = [t for t in base if t is not None]
    if base and len(converged) == len(base):
        out["convergence_time_s"] = _fmt(max(converged))  # of all base-space errors
    if ev.innovation is not None:
        out["innovation_rmse_m"] = _fmt(ev.innovation.rmse)
    if run.smoothed is not None:  # the smoother: converged, or not (and why: the warnings)
        out["smoother"] = "converged" if run.smoothed.converged else "not converged"
        four = ev.smoothed_ate.get(AlignmentMethod.FOUR_DOF)
        if four is not None:
            out["smoothed_ate_rmse_4dof_m"] = _fmt(four.rmse)
        chosen = ev.smoothed_map_error.get(ev.settings.alignment)
        if chosen is not None:
            out["smoothed_map_error_rmse_m"] = _fmt(chosen.rmse)
        if ev.smoothed_map_shape is not None:
            out["smoothed_map_shape_rmse_m"] = _fmt(ev.smoothed_map_shape.rmse)
        c, fit = run.smoothed.calibration, run.smoothed.fit
        if run.smoothed.converged:  # the calibration found (when estimated), the model's fit
            if c.rotation_estimated:
                out["smoother_rotation_deg"] = _fmt(math.degrees(c.angle))
            if c.time_offset_estimated:
                out["smoother_time_offset_ms"] = _fmt(c.time_offset * 1e3)
            out["smoother_residual_scale_detections"] = _fmt(fit.detections)
            out["smoother_residual_scale_imu"] = _fmt(fit.imu)
    return out


def run_job(job: BatchJob, messages: Any = None) -> BatchOutcome:
    """Run, evaluate and report one log; every error becomes the outcome (never raises).

    ``messages``: a queue that receives ``(job name, messages read, total)`` as the log is
    read (the batch's progress inside the logs), or ``None``.
    """

    def progress(done: int, total: int) -> None:
        messages.put((job.name, done, total))

    try:
        result = run_log(
            job.log,
            job.output,
            job.config,
            force=job.force,
            progress=None if messages is None else progress,
        )
        _, evaluation = make_report(job.output, job.report, job.settings, force=job.force)
        return BatchOutcome(job, values=_values(result, evaluation), partial=result.partial or "")
    except (ConfigError, ObserverError) as err:
        return BatchOutcome(job, "config", str(err))
    except LogError as err:
        return BatchOutcome(job, "log", str(err))
    except OutputError as err:
        return BatchOutcome(job, "output", str(err))
    except LislamError as err:
        return BatchOutcome(job, "internal", str(err))
    except Exception as err:
        return BatchOutcome(job, "internal", f"{job.log}: {type(err).__name__}: {err}")


# -- executors ----------------------------------------------------------------------------


@contextmanager
def _executor(kind: str, jobs: int, scheduler: str | None) -> Iterator[Executor]:
    if kind == "process":
        context = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(max_workers=jobs, mp_context=context) as pool:
            yield pool
        return
    if kind != "dask":
        raise ConfigError(f"unknown executor {kind!r} (choose process or dask)")
    if not scheduler:
        raise ConfigError("--executor dask needs --scheduler ADDRESS (e.g. tcp://host:8786)")
    try:
        import distributed  # noqa: PLC0415
    except ImportError as err:
        raise ConfigError(
            "--executor dask needs dask.distributed: pip install '.[dask]' in the lislam clone "
            "(or pip install 'dask[distributed]')"
        ) from err
    try:
        client_type: Any = distributed.Client  # untyped
        client: Any = client_type(scheduler, timeout=30, set_as_default=False)
    except (OSError, TimeoutError) as err:
        raise ConfigError(f"cannot connect to the Dask scheduler {scheduler}: {err}") from err
    try:
        executor: Executor = client.get_executor(pure=False)
        yield executor
    finally:
        client.close()


@contextmanager
def _message_queue(wanted: bool) -> Iterator[Any]:
    """A queue the worker processes can put progress on (a manager's), or ``None``."""
    if not wanted:
        yield None
        return
    with multiprocessing.get_context("spawn").Manager() as manager:
        yield manager.Queue()


# -- summaries ----------------------------------------------------------------------------


def _rel(path: Path, base: Path) -> str:
    return path.relative_to(base).as_posix()


def summary_csv(outcomes: Iterable[BatchOutcome], results: Path) -> str:
    """The CSV text of the summary (columns ``SUMMARY_COLUMNS``)."""
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=SUMMARY_COLUMNS, lineterminator="\n")
    writer.writeheader()
    for o in outcomes:
        row = dict.fromkeys(SUMMARY_COLUMNS, "")
        row.update(o.values)
        row["log"] = str(o.job.log)
        row["status"] = o.status
        row["error_kind"] = o.error_kind
        row["error"] = o.error or o.partial
        if o.ok:
            row["output"] = _rel(o.job.output, results)
            row["report"] = _rel(o.job.report / "index.html", results)
        writer.writerow(row)
    return buf.getvalue()


def _cell(value: str) -> str:
    """A number of the summary to four significant digits (the CSV keeps every digit)."""
    return f"{float(value):.4g}" if value else ""


def index_html(outcomes: Iterable[BatchOutcome], results: Path) -> str:
    """The HTML index of a batch: one row per log, linking its report."""
    rows = []
    items = list(outcomes)
    for o in items:
        name = html.escape(o.job.name)
        if o.ok:
            href = html.escape(quote(_rel(o.job.report / "index.html", results)), quote=True)
            link = f'<a href="{href}">{name}</a>'
            status = f"partial: {html.escape(o.partial)}" if o.partial else "ok"
        else:
            link = name
            status = f"failed ({html.escape(o.error_kind)}): {html.escape(o.error)}"
        cells = [
            link,
            f"<code>{html.escape(str(o.job.log))}</code>",
            status,
            *(
                _cell(o.values.get(c, ""))
                for c in (
                    "duration_s",
                    "ate_rmse_4dof_m",
                    "rpe_translation_rmse_m",
                    "convergence_time_s",
                )
            ),
        ]
        rows.append("<tr>" + "".join(f"<td>{c}</td>" for c in cells) + "</tr>")
    failed = sum(not o.ok for o in items)
    head = [
        "report",
        "log",
        "status",
        "duration [s]",
        "ATE RMSE 4-DoF [m]",
        "RPE RMSE [m]",
        "base-space errors converged [s]",
    ]
    return (
        '<!DOCTYPE html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n'
        '<meta http-equiv="Content-Security-Policy" '
        "content=\"default-src 'none'; style-src 'unsafe-inline'\">\n"
        "<title>lislam batch</title>\n<style>body{font-family:sans-serif;margin:2em}"
        "table{border-collapse:collapse}td,th{border:1px solid #ccc;padding:.2em .6em}"
        "</style>\n</head>\n<body>\n<h1>lislam batch</h1>\n"
        f"<p>{len(items)} logs, {len(items) - failed} succeeded, {failed} failed. "
        'All numbers: <a href="summary.csv">summary.csv</a>.</p>\n<table>\n<tr>'
        + "".join(f"<th>{h}</th>" for h in head)
        + "</tr>\n"
        + "\n".join(rows)
        + "\n</table>\n</body>\n</html>\n"
    )


# -- the whole batch ----------------------------------------------------------------------


def run_batch(
    source: str,
    results: Path,
    config: RunConfig | None = None,
    settings: EvaluationSettings | None = None,
    *,
    jobs: int | None = None,
    executor: str = "process",
    scheduler: str | None = None,
    force: bool = False,
    progress: ProgressCallback | None = None,
    messages: ProgressCallback | None = None,
) -> BatchResult:
    """Run every log of ``source`` (a directory or a glob) into ``results``.

    ``progress`` gets ``(logs done, logs)``; ``messages`` (process executor only)
    ``(messages read, messages)`` summed over the logs that have started.

    Raises ``LogError`` when no log is found, ``OutputError`` when ``results`` holds
    files and ``force`` is not given, ``ConfigError`` for a bad executor or missing
    extra; per-log failures are outcomes, never exceptions.
    """
    require_matplotlib()
    results = Path(results)
    if results.exists() and not results.is_dir():
        raise OutputError(f"{results}: is not a directory")
    if results.is_dir() and any(results.iterdir()) and not force:
        raise OutputError(f"{results}: is not empty (use --force to overwrite its results)")
    logs = discover(source, exclude=results)
    if not logs:
        raise LogError(f"{source}: no logs found (.mcap, .bag or ROS 2 bag directories)")
    try:
        results.mkdir(exist_ok=True)
    except OSError as err:
        raise OutputError(f"{results}: cannot create: {err.strerror or err}") from err
    planned = plan_jobs(
        logs, results, config or RunConfig(), settings or EvaluationSettings(), force=force
    )
    workers = max(1, jobs if jobs is not None else (os.cpu_count() or 1))
    outcomes: dict[int, BatchOutcome] = {}
    with (
        _executor(executor, min(workers, len(planned)), scheduler) as pool,
        _message_queue(messages is not None and executor == "process") as queue,
    ):
        futures: dict[Future[BatchOutcome], int] = {
            pool.submit(run_job, job, queue): k for k, job in enumerate(planned)
        }
        if progress is not None:
            progress(0, len(planned))
        read: dict[str, tuple[int, int]] = {}  # job name -> (messages read, total)
        pending = set(futures)
        while pending:
            finished, pending = wait(pending, timeout=0.25, return_when=FIRST_COMPLETED)
            if queue is not None and messages is not None:
                while not queue.empty():
                    name, done, total = queue.get()
                    read[name] = (done, total)
                messages(sum(d for d, _ in read.values()), sum(t for _, t in read.values()))
            for future in finished:
                k = futures[future]
                try:
                    outcomes[k] = future.result()
                except Exception as err:  # a worker died (killed, out of memory)
                    outcomes[k] = BatchOutcome(planned[k], "internal", f"worker failed: {err}")
                if progress is not None:
                    progress(len(outcomes), len(planned))
    ordered = tuple(outcomes[k] for k in range(len(planned)))
    base = results.resolve()
    csv_path, index_path = results / "summary.csv", results / "index.html"
    write_atomic(csv_path, summary_csv(ordered, base).encode("utf-8"), force=True)
    write_atomic(index_path, index_html(ordered, base).encode("utf-8"), force=True)
    return BatchResult(ordered, csv_path, index_path)
