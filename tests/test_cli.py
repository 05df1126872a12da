"""The command line in-process: exit codes, one-line messages, outputs never clobbered."""

from __future__ import annotations

import hashlib
import re
from pathlib import Path

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from lislam_cli.cli import EXIT_CODES, NO_SMOOTHER, app
from lislam_cli.config.runconfig import RunConfig, config_from_dict, load_config
from lislam_cli.core.events import ImuSample
from lislam_cli.errors import ConfigError
from lislam_cli.logs.write import McapLogWriter
from lislam_cli.msgs import conversions, typestore
from lislam_cli.version import __version__

ROOT = Path(__file__).resolve().parent.parent
runner = CliRunner()


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture(scope="module")
def short_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("logs") / "short.mcap"
    res = runner.invoke(app, ["simulate", "figure8", "-o", str(path), "--duration", "3"])
    assert res.exit_code == 0, res.output
    return path


def test_version() -> None:
    res = runner.invoke(app, ["--version"])
    assert res.exit_code == 0
    assert res.output.strip() == f"lislam {__version__}"


def test_help_lists_every_command_with_one_line() -> None:
    res = runner.invoke(app, ["--help"])
    assert res.exit_code == 0
    for command in ("run", "simulate"):
        assert re.search(rf"^  {command}\s+\S", res.output, re.MULTILINE), res.output
    res = runner.invoke(app, ["simulate", "--help"])
    for command in ("paper", "figure8"):
        assert re.search(rf"^  {command}\s+\S", res.output, re.MULTILINE), res.output


def test_readme_documents_every_command() -> None:
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    for command in ("lislam run", "lislam simulate paper", "lislam simulate figure8"):
        assert command in readme
    for code, meaning in EXIT_CODES.items():
        assert re.search(rf"\|\s*{code}\s*\|", readme), f"exit code {code} ({meaning})"


def test_run_writes_default_output_beside_input(short_log: Path, tmp_path: Path) -> None:
    log = tmp_path / "in.mcap"
    log.write_bytes(short_log.read_bytes())
    before = _sha(log)
    res = runner.invoke(app, ["run", str(log)])
    assert res.exit_code == 0, res.output
    assert (tmp_path / "in.lislam.mcap").is_file()
    assert "RMS errors" in res.output
    assert _sha(log) == before


def test_run_says_when_the_smoother_is_missing(
    short_log: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Without gtsam the default run writes the observer's estimate and says what is missing;
    ``--no-smooth`` asked for that, so it says nothing."""
    monkeypatch.setattr("lislam_cli.cli.smoother_available", lambda: False)
    monkeypatch.setattr("lislam_cli.run.pipeline.smoother_available", lambda: False)
    res = runner.invoke(app, ["run", str(short_log), "-o", str(tmp_path / "a.mcap")])
    assert res.exit_code == 0, res.output
    assert NO_SMOOTHER in res.output
    assert "smoother:" not in res.output.replace(NO_SMOOTHER, "")
    res = runner.invoke(app, ["run", str(short_log), "-o", str(tmp_path / "b.mcap"), "--no-smooth"])
    assert res.exit_code == 0, res.output
    assert NO_SMOOTHER not in res.output


def test_run_refuses_to_overwrite(short_log: Path, tmp_path: Path) -> None:
    out = tmp_path / "out.mcap"
    out.write_bytes(b"keep me")
    res = runner.invoke(app, ["run", str(short_log), "-o", str(out)])
    assert res.exit_code == 4
    assert "--force" in res.output
    assert out.read_bytes() == b"keep me"
    res = runner.invoke(app, ["run", str(short_log), "-o", str(out), "--force"])
    assert res.exit_code == 0, res.output
    assert out.read_bytes() != b"keep me"


def test_run_never_writes_over_its_input(short_log: Path) -> None:
    before = _sha(short_log)
    res = runner.invoke(app, ["run", str(short_log), "-o", str(short_log), "--force"])
    assert res.exit_code == 4
    assert _sha(short_log) == before
    assert res.output.count("\n") == 1


def test_two_runs_are_byte_identical(short_log: Path, tmp_path: Path) -> None:
    a, b = tmp_path / "a.mcap", tmp_path / "b.mcap"
    assert runner.invoke(app, ["run", str(short_log), "-o", str(a)]).exit_code == 0
    assert runner.invoke(app, ["run", str(short_log), "-o", str(b)]).exit_code == 0
    assert a.read_bytes() == b.read_bytes()


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("observer:\n  gainz: {}\n", "observer.gainz"),
        ("observer:\n  gains: {k_R: -1}\n", "k_R"),
        ("observer:\n  gains: {k_v: yes}\n", "observer.gains.k_v"),
        ("observer:\n  gains: {k_p: 1.0, k_x: -2.0}\n", "k_p + n k_x"),
        ("observer:\n  form: average\n", "observer.form"),
        ("observer:\n  gravity: [0, 0]\n", "observer.gravity"),
        ("initial:\n  attitude: {euler: [0, 0, 0]}\n", "initial.attitude.euler"),
        ("topics: [a, b]\n", "topics"),
        ("- just\n- a list\n", "mapping"),
        ("observer: {gains: {k_R: 1}\n", "not valid YAML"),
        ("observer:\n  gains: {k_R: 2.0\n  form: sum\n", "line 3, column 7"),
    ],
)
def test_bad_config_is_a_usage_error(
    short_log: Path, tmp_path: Path, text: str, needle: str
) -> None:
    cfg = tmp_path / "bad.yaml"
    cfg.write_text(text, encoding="utf-8")
    res = runner.invoke(
        app, ["run", str(short_log), "-o", str(tmp_path / "o.mcap"), "--config", str(cfg)]
    )
    assert res.exit_code == 2, res.output
    assert needle in res.output
    assert str(cfg) in res.output
    assert res.output.count("\n") == 1
    assert not (tmp_path / "o.mcap").exists()


def test_debug_keeps_the_exit_code(short_log: Path, tmp_path: Path) -> None:
    """``--debug`` adds the traceback; the exit code is the error's, not 1."""
    cfg = tmp_path / "bad.yaml"
    cfg.write_text("observer:\n  form: average\n", encoding="utf-8")
    args = ["run", str(short_log), "-o", str(tmp_path / "o.mcap"), "--config", str(cfg)]
    res = runner.invoke(app, ["--debug", *args])
    assert res.exit_code == 2, res.output
    assert "Traceback (most recent call last)" in res.output
    assert res.output.rstrip().splitlines()[-1].startswith("lislam: error: ")


@pytest.mark.parametrize(
    ("command", "option"), [("figure8", "--gyro-bias"), ("euroc", "--rotation-error")]
)
def test_vector_options_say_how_to_write_them(command: str, option: str) -> None:
    res = runner.invoke(app, ["simulate", command, "--help"], env={"COLUMNS": "200"})
    assert f"{option} X Y Z" in res.output
    assert "<float,float,float>" not in res.output
    assert "<list[str]>" not in res.output
    assert "spaces between" in res.output


def test_install_hints_need_no_package_index() -> None:
    """lislam is installed from its clone: every hint says ``pip install '.[extra]'``."""
    for path in [*(ROOT / "lislam_cli").rglob("*.py"), ROOT / "README.md"]:
        text = path.read_text(encoding="utf-8")
        assert "install 'lislam[" not in text, path
        assert 'install "lislam[' not in text, path


def test_missing_and_unreadable_logs(tmp_path: Path) -> None:
    res = runner.invoke(app, ["run", str(tmp_path / "nope.mcap")])
    assert res.exit_code == 3
    assert "nope.mcap" in res.output
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"this is not an mcap file at all")
    res = runner.invoke(app, ["run", str(junk)])
    assert res.exit_code == 3
    assert res.output.count("\n") == 1
    assert not (tmp_path / "junk.lislam.mcap").exists()


def test_log_without_landmarks_says_so(tmp_path: Path) -> None:
    """A log with only an IMU stream: one line, exit code 3, no output file."""
    log = tmp_path / "imu_only.mcap"
    with McapLogWriter(log) as w:
        for k in range(10):
            s = ImuSample(10**9 + k * 5_000_000, np.zeros(3), np.array([0.0, 0.0, 9.81]), "imu")
            w.write("/imu", typestore.IMU, conversions.imu_to_msg(s), s.stamp_ns)
    res = runner.invoke(app, ["run", str(log)])
    assert res.exit_code == 3
    assert "no landmark topic" in res.output
    assert not (tmp_path / "imu_only.lislam.mcap").exists()


def test_readme_config_example_is_the_defaults() -> None:
    """The observer and initial sections of the README's config block are the defaults."""
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    block = readme[readme.index("```yaml\nobserver:") + len("```yaml\n") :]
    data = yaml.safe_load(block[: block.index("```")])
    cfg = config_from_dict({"observer": data["observer"], "initial": data["initial"]})
    assert cfg.observer == RunConfig().observer
    assert cfg.initial == RunConfig().initial


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("observer:\n  warmup: -1\n", "observer.warmup"),
        ("observer:\n  warmup: soon\n", "observer.warmup"),
        ("observer:\n  bias: {settle: -0.1}\n", "observer.bias.settle"),
        ("observer:\n  bias: {rot_after: -1}\n", "observer.bias.rot_after"),
        ("observer:\n  bias: {decay: -1}\n", "observer.bias.decay"),
        ("observer:\n  bias: {decay_floor: 1.5}\n", "observer.bias.decay_floor"),
    ],
)
def test_bad_warmup_and_settle_are_config_errors(text: str, needle: str) -> None:
    with pytest.raises(ConfigError, match=needle):
        config_from_dict(yaml.safe_load(text))


def test_warmup_and_settle_round_trip_and_paper_has_neither() -> None:
    cfg = config_from_dict({"observer": {"warmup": 7.5, "bias": {"settle": 0.02}}})
    assert cfg.observer.warmup == 7.5
    assert cfg.observer.bias.settle == 0.02
    again = config_from_dict({"observer": cfg.as_dict()["observer"]})
    assert again.observer == cfg.observer
    paper = load_config(ROOT / "sample_logs" / "paper.yaml").observer
    assert paper.warmup == 0.0
    assert paper.bias.settle == 0.0


def test_rot_after_round_trips_and_paper_has_none() -> None:
    cfg = config_from_dict({"observer": {"bias": {"rot_after": 3.0}}})
    assert cfg.observer.bias.rot_after == 3.0
    again = config_from_dict({"observer": cfg.as_dict()["observer"]})
    assert again.observer == cfg.observer
    paper = load_config(ROOT / "sample_logs" / "paper.yaml").observer
    assert not paper.bias.enabled
    assert paper.bias.k_rot == 0.0


def test_decay_settings_round_trip() -> None:
    bias = {"decay": 45.0, "decay_floor": 0.2, "decay_after": 7.0}
    cfg = config_from_dict({"observer": {"bias": bias}})
    b = cfg.observer.bias
    assert (b.decay, b.decay_floor, b.decay_after) == (45.0, 0.2, 7.0)
    again = config_from_dict({"observer": cfg.as_dict()["observer"]})
    assert again.observer == cfg.observer
