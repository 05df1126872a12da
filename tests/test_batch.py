"""lislam batch: parallel runs, failures reported not fatal, summary and index, Dask."""

from __future__ import annotations

import csv
import re
import shutil
from pathlib import Path

import pytest
from typer.testing import CliRunner

from lislam_cli.batch import discover, plan_jobs, run_batch, run_job
from lislam_cli.cli import app
from lislam_cli.config.runconfig import RunConfig
from lislam_cli.errors import LogError, OutputError
from lislam_cli.evaluation.metrics import EvaluationSettings
from tests.evalruns import figure8_log

pytest.importorskip("matplotlib")
runner = CliRunner()


@pytest.fixture
def logs(tmp_path: Path) -> Path:
    """Two good logs (one in a subdirectory), one broken, one lislam output to skip."""
    root = tmp_path / "logs"
    (root / "day2").mkdir(parents=True)
    shutil.copy(figure8_log(), root / "a.mcap")
    shutil.copy(figure8_log(), root / "day2" / "b.mcap")
    (root / "broken.mcap").write_bytes(b"not an mcap file")
    (root / "a.lislam.mcap").write_bytes(b"an earlier output")
    return root


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


@pytest.mark.slow
def test_batch_runs_every_log_and_reports_failures(logs: Path, tmp_path: Path) -> None:
    results = tmp_path / "results"
    res = runner.invoke(app, ["batch", str(logs), "-o", str(results), "--jobs", "2"])
    assert res.exit_code == 6, res.output
    assert "2 of 3 logs succeeded" in res.output
    assert "broken.mcap" in res.output
    rows = _rows(results / "summary.csv")
    assert [Path(r["log"]).name for r in rows] == ["a.mcap", "broken.mcap", "b.mcap"]
    assert [r["status"] for r in rows] == ["ok", "failed", "ok"]
    assert rows[1]["error_kind"] == "log"
    assert "broken.mcap" in rows[1]["error"]
    for row in (rows[0], rows[2]):
        assert (results / row["output"]).is_file()
        assert (results / row["report"]).is_file()
        assert float(row["ate_rmse_4dof_m"]) < 1.0
        assert 0.0 <= float(row["map_shape_rmse_m"]) <= float(row["map_error_rmse_m"]) + 1e-12
        assert row["imu_messages"] == "801"
        if row["smoother"] == "converged":  # with the smooth extra: the model's fit, per log
            assert 0.5 < float(row["smoother_residual_scale_detections"]) < 1.5
            assert float(row["smoother_time_offset_ms"]) == pytest.approx(0.0, abs=5.0)
    assert rows[2]["output"] == "day2__b.lislam.mcap"
    index = (results / "index.html").read_text()
    links = re.findall(r'<a href="([^"]+)">', index)
    assert links == ["summary.csv", "a.report/index.html", "day2__b.report/index.html"]
    assert all((results / link).is_file() for link in links)
    assert "failed (log)" in index
    assert rows[0]["duration_s"] == "4.0"  # (end - start) / 1e9: one rounding
    cells = re.findall(r"<td>([-+.e0-9]+)</td>", index)
    assert cells
    assert all(c == f"{float(c):.4g}" for c in cells), cells  # one format: 4 digits
    assert "base-space errors converged [s]" in index
    # the two copies of one log give the same numbers: no clock in the summary
    assert {k: v for k, v in rows[0].items() if k not in ("log", "output", "report")} == {
        k: v for k, v in rows[2].items() if k not in ("log", "output", "report")
    }


@pytest.mark.slow
def test_batch_reports_progress_inside_the_logs(tmp_path: Path) -> None:
    """``messages`` follows the logs being read (worker processes), not only logs done."""
    logs = tmp_path / "logs"
    logs.mkdir()
    shutil.copy(figure8_log(), logs / "a.mcap")
    done: list[tuple[int, int]] = []
    read: list[tuple[int, int]] = []
    result = run_batch(
        str(logs),
        tmp_path / "results",
        jobs=1,
        progress=lambda d, t: done.append((d, t)),
        messages=lambda d, t: read.append((d, t)),
    )
    assert [o.status for o in result.outcomes] == ["ok"]
    assert done == [(0, 1), (1, 1)]
    assert read[-1][0] == read[-1][1] > 0


def test_batch_refuses_non_empty_results_and_finds_nothing(logs: Path, tmp_path: Path) -> None:
    results = tmp_path / "results"
    results.mkdir()
    (results / "keep.txt").write_text("keep")
    res = runner.invoke(app, ["batch", str(logs), "-o", str(results)])
    assert res.exit_code == 4
    assert "--force" in res.output
    empty = tmp_path / "empty"
    res = runner.invoke(app, ["batch", str(tmp_path / "none" / "*.mcap"), "-o", str(empty)])
    assert res.exit_code == 3
    assert "no logs found" in res.output
    with pytest.raises(LogError):
        run_batch(str(tmp_path / "nothing"), tmp_path / "r2")
    with pytest.raises(OutputError):
        run_batch(str(logs), results)


def test_discover_and_names(logs: Path, tmp_path: Path) -> None:
    bag = logs / "ros2bag"
    bag.mkdir()
    (bag / "metadata.yaml").write_text("rosbag2_bagfile_information: {}\n")
    (bag / "ros2bag_0.mcap").write_bytes(b"")
    (logs / "a.bag").write_bytes(b"")
    (logs / ".hidden.mcap").write_bytes(b"")
    found = discover(str(logs), exclude=logs / "day2")
    assert [p.name for p in found] == ["a.bag", "a.mcap", "broken.mcap", "ros2bag"]
    assert [p.name for p in discover(str(logs / "**" / "b.mcap"))] == ["b.mcap"]
    jobs = plan_jobs(found, tmp_path / "r", RunConfig(), EvaluationSettings(), force=False)
    assert [j.name for j in jobs] == ["a_bag", "a_mcap", "broken", "ros2bag"]


def test_a_job_never_raises(tmp_path: Path) -> None:
    (job,) = plan_jobs(
        [tmp_path / "missing.mcap"], tmp_path, RunConfig(), EvaluationSettings(), force=False
    )
    outcome = run_job(job)
    assert not outcome.ok
    assert outcome.error_kind == "log"
    assert "missing.mcap" in outcome.error


@pytest.mark.slow
def test_batch_on_a_dask_cluster(logs: Path, tmp_path: Path) -> None:
    distributed = pytest.importorskip("distributed")
    (logs / "broken.mcap").unlink()
    shutil.rmtree(logs / "day2")
    with distributed.LocalCluster(
        n_workers=1,
        threads_per_worker=2,
        processes=False,  # threads in this process, but a real TCP scheduler on loopback
        protocol="tcp",
        host="127.0.0.1",
        dashboard_address=None,
    ) as cluster:
        result = run_batch(
            str(logs),
            tmp_path / "results",
            executor="dask",
            scheduler=cluster.scheduler_address,
        )
        assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
    assert result.failed == 0
    assert [o.job.name for o in result.outcomes] == ["a"]
    assert all((o.job.report / "index.html").is_file() for o in result.outcomes)


def test_dask_executor_needs_a_scheduler(logs: Path, tmp_path: Path) -> None:
    res = runner.invoke(app, ["batch", str(logs), "-o", str(tmp_path / "r"), "--executor", "dask"])
    assert res.exit_code == 2
    assert "--scheduler" in res.output
    res = runner.invoke(app, ["batch", str(logs), "-o", str(tmp_path / "r"), "--executor", "x"])
    assert res.exit_code == 2


@pytest.mark.slow
def test_a_damaged_log_is_partial_not_ok(tmp_path: Path) -> None:
    """A truncated log is run up to the damage: status partial, exit code 5."""
    root = tmp_path / "logs"
    root.mkdir()
    data = figure8_log().read_bytes()
    (root / "cut.mcap").write_bytes(data[: int(len(data) * 0.8)])
    shutil.copy(figure8_log(), root / "whole.mcap")
    results = tmp_path / "results"
    res = runner.invoke(app, ["batch", str(root), "-o", str(results), "--jobs", "1"])
    assert res.exit_code == 5, res.output
    assert "2 of 2 logs succeeded (1 partial)" in res.output
    rows = _rows(results / "summary.csv")
    assert [r["status"] for r in rows] == ["partial", "ok"]
    assert "damaged" in rows[0]["error"]
    assert "partial: " in (results / "index.html").read_text()
