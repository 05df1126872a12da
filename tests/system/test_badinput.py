"""Bad input (issue 7): one line, the right exit code, no output left, the input untouched.

Every damaged file is generated in ``tmp_path`` from a small valid log (no binaries are
committed). ``docs/bad-input.md`` is the table these tests check.
"""

from __future__ import annotations

import hashlib
import struct
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import Writer
from typer.testing import CliRunner

from lislam_cli import cli
from lislam_cli.cli import app
from lislam_cli.core.events import ImuSample
from lislam_cli.logs.read import open_log
from lislam_cli.logs.recovery import MAX_CHUNK_BYTES, scan
from lislam_cli.logs.write import McapLogWriter
from lislam_cli.msgs import conversions as m
from lislam_cli.msgs import typestore
from lislam_cli.observer import estimator
from lislam_cli.run import blocks, pipeline, reorder
from lislam_cli.sim.scenarios import Figure8Scenario, simulate
from lislam_cli.sim.write import write_simulation

runner = CliRunner()
T0 = 10**9
LANDMARKS = np.array([[2.0, 0.0, 1.0], [0.0, 3.0, 0.5], [-2.0, -1.0, 0.0], [1.0, -2.0, 2.0]])

ImuEdit = Callable[[int, int, Any, Any], tuple[int, Any, Any] | None]
FrameEdit = Callable[[int, int, list[int], Any], tuple[int, list[int], Any] | None]


def make_log(
    path: Path,
    seconds: float = 3.0,
    imu: ImuEdit | None = None,
    frame: FrameEdit | None = None,
) -> Path:
    """A stationary IMU at 100 Hz, four landmarks in the IMU frame at 10 Hz.

    ``imu(k, t, gyro, accel)`` and ``frame(j, t, ids, positions)`` change a message (its
    header stamp, values) or drop it (``None``); the log time stays the nominal ``t``.
    """
    with McapLogWriter(path, force=True) as w:
        for k in range(int(seconds * 100)):
            t = T0 + k * 10_000_000
            stamp, gyro, accel = t, np.zeros(3), np.array([0.0, 0.0, 9.81])
            if imu is not None:
                edited = imu(k, t, gyro, accel)
                if edited is None:
                    continue
                stamp, gyro, accel = edited
            w.write("/imu", typestore.IMU, m.imu_to_msg(ImuSample(stamp, gyro, accel, "imu")), t)
            if k % 10 == 0:
                got: tuple[int, list[int], Any] | None = (t, [1, 2, 3, 4], LANDMARKS.copy())
                if frame is not None:
                    got = frame(k // 10, t, [1, 2, 3, 4], LANDMARKS.copy())
                if got is not None:
                    msg = m.landmarks_to_msg(got[0], "imu", got[1], got[2])
                    w.write("/landmarks", typestore.LANDMARK_ARRAY, msg, t)
    return path


def sha(path: Path) -> str:
    h = hashlib.sha256()
    for f in sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]:
        h.update(f.read_bytes())
    return h.hexdigest()


def run(args: list[str]) -> Any:
    return runner.invoke(app, args)


def expect_failure(
    log: Path, code: int, needles: tuple[str, ...], extra: tuple[str, ...] = ()
) -> str:
    """``lislam run log``: exit ``code``, one line naming every needle, nothing written."""
    out = log.parent / "out.mcap"
    before = sha(log)
    res = run(["run", str(log), "-o", str(out), *extra])
    assert res.exit_code == code, res.output
    assert res.output.count("\n") == 1, res.output
    assert "Traceback" not in res.output
    for needle in needles:
        assert needle in res.output, (needle, res.output)
    assert not out.exists()
    assert not list(log.parent.glob(".*.tmp-*")), "a temporary file was left behind"
    assert sha(log) == before
    return str(res.output)


def run_ok(log: Path) -> tuple[Any, Path]:
    out = log.parent / "out.mcap"
    before = sha(log)
    res = run(["run", str(log), "-o", str(out), "--force"])
    assert sha(log) == before
    return res, out


def lislam_metadata(path: Path) -> dict[str, str]:
    with path.open("rb") as f:
        for record in make_reader(f).iter_metadata():
            if record.name == "lislam":
                return dict(record.metadata)
    raise AssertionError("no lislam metadata")


def estimates(path: Path) -> tuple[np.ndarray, dict[int, np.ndarray]]:
    """Positions of /lislam/pose and the final map of /lislam/landmarks."""
    xs, final = [], {}
    with open_log(path) as log:
        for raw in log.messages(["/lislam/pose", "/lislam/landmarks"]):
            if raw.topic == "/lislam/pose":
                p = raw.msg.pose.position
                xs.append([p.x, p.y, p.z])
            else:
                final = {
                    int(lm.id): np.array([lm.position.x, lm.position.y, lm.position.z])
                    for lm in raw.msg.landmarks
                }
    return np.array(xs), final


@pytest.fixture(scope="module")
def figure8(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("logs") / "f8.mcap"
    write_simulation(simulate(Figure8Scenario(duration=4.0, seed=1)), path)
    return path


@pytest.fixture(scope="module")
def figure8_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("logs") / "f8.bag"
    write_simulation(simulate(Figure8Scenario(duration=2.0, seed=1)), path, fmt="ros1")
    return path


# -- damaged files ------------------------------------------------------------------------


@pytest.mark.slow
def test_truncated_mcap_is_read_up_to_the_damage(figure8: Path, tmp_path: Path) -> None:
    data = figure8.read_bytes()
    cut = tmp_path / "cut.mcap"
    seen = set()
    for frac in (0.0005, 0.02, 0.15, 0.35, 0.5, 0.65, 0.8, 0.95, 0.999):
        cut.write_bytes(data[: int(len(data) * frac)])
        before = sha(cut)
        res, out = run_ok(cut)
        seen.add(res.exit_code)
        assert sha(cut) == before
        assert "Traceback" not in res.output
        if res.exit_code == 5:
            meta = lislam_metadata(out)
            assert meta["partial"] == "true"
            assert "truncated" in meta["partial_reason"]
            assert "% intact" in res.output
            assert "messages read before it" in res.output
            out.unlink()
        elif res.exit_code == 3:  # nothing readable before the damage
            assert res.output.count("\n") == 1
            assert "cut.mcap" in res.output
            assert not out.exists()
        else:  # damage after the data section: nothing lost, a warning
            assert res.exit_code == 0, res.output
            assert "partial" not in lislam_metadata(out)
            out.unlink()
    assert {3, 5} <= seen


def test_recovered_share_of_a_truncated_file(figure8: Path, tmp_path: Path) -> None:
    """The messages recovered track the bytes kept (lz4 blocks of a cut chunk included)."""
    data = figure8.read_bytes()
    total = scan(figure8).messages
    cut = tmp_path / "cut.mcap"
    for frac in (0.25, 0.5, 0.75):
        cut.write_bytes(data[: int(len(data) * frac)])
        found = scan(cut)
        assert found.damage is not None
        assert found.damage.partial
        assert found.messages >= (frac - 0.1) * total, (frac, found.messages, total)


def test_flipped_bytes_in_chunks_fail_the_crc(figure8: Path, tmp_path: Path) -> None:
    data = figure8.read_bytes()
    bad = tmp_path / "flip.mcap"
    for pos in range(len(data) // 10, len(data) // 2, len(data) // 23):
        corrupt = bytearray(data)
        corrupt[pos] ^= 0x40
        bad.write_bytes(bytes(corrupt))
        found = scan(bad)
        assert found.damage is not None, pos
        res, out = run_ok(bad)
        assert res.exit_code in (3, 5), res.output
        if res.exit_code == 5:
            assert lislam_metadata(out)["partial"] == "true"
            out.unlink()


def _first_chunk(data: bytes) -> int:
    pos = 8
    while True:
        opcode, length = struct.unpack_from("<BQ", data, pos)
        if opcode == 0x06:
            return pos
        pos += 9 + length


def test_chunk_claiming_an_absurd_size_is_refused(figure8: Path, tmp_path: Path) -> None:
    data = bytearray(figure8.read_bytes())
    pos = _first_chunk(bytes(data)) + 9 + 16  # opcode, length, start, end: uncompressed_size
    for claim in (MAX_CHUNK_BYTES + 1, 2**62):
        struct.pack_into("<Q", data, pos, claim)
        bad = tmp_path / "huge.mcap"
        bad.write_bytes(bytes(data))
        found = scan(bad)
        assert found.damage is not None
        assert "refused" in found.damage.reason
        expect_failure(bad, 3, ("huge.mcap", "refused"))


@pytest.mark.parametrize(
    ("content", "needle"),
    [(b"", "empty"), (b"\x89MCAX0\r\n" + b"\0" * 100, "bad magic"), (b"hello" * 50, "magic")],
)
def test_not_an_mcap(tmp_path: Path, content: bytes, needle: str) -> None:
    log = tmp_path / "x.mcap"
    log.write_bytes(content)
    expect_failure(log, 3, ("x.mcap", needle))


def test_directory_and_unknown_format(tmp_path: Path, figure8: Path) -> None:
    (tmp_path / "d").mkdir()
    expect_failure(tmp_path / "d", 3, ("directory without metadata.yaml",))
    other = tmp_path / "log.txt"
    other.write_bytes(b"text")
    expect_failure(other, 3, ("unknown log format",))
    res = run(["run", str(figure8), "--config", str(tmp_path / "d"), "-o", str(tmp_path / "o")])
    assert res.exit_code == 2, res.output
    assert res.output.count("\n") == 1, res.output
    res = run(["run", str(figure8), "-o", str(tmp_path / "d")])
    assert res.exit_code == 4, res.output
    assert "is a directory" in res.output, res.output


@pytest.mark.slow  # test-time budget (issue 14): CI runs it (python -m pytest -m slow)
def test_truncated_ros1_bag(figure8_bag: Path, tmp_path: Path) -> None:
    """A cut ROS 1 bag (its index at the end lost) is read record by record up to the
    last complete message (``logs.bag_recovery``): exit 5 and partial, exit 3 when nothing
    is readable, exit 0 with a warning when only the index was cut."""
    data = figure8_bag.read_bytes()
    cut = tmp_path / "cut.bag"
    for frac in (0.0, 0.001):
        cut.write_bytes(data[: int(len(data) * frac)])
        expect_failure(cut, 3, ("cut.bag",))
    for frac in (0.1, 0.5, 0.9):
        cut.write_bytes(data[: int(len(data) * frac)])
        res, out = run_ok(cut)
        assert res.exit_code == 5, res.output
        assert "Traceback" not in res.output
        assert "cut.bag: damaged at byte" in res.output
        assert "cut short" in res.output
        meta = lislam_metadata(out)
        assert meta["partial"] == "true"
        assert "cut short" in meta["partial_reason"]
        out.unlink()
    cut.write_bytes(data[:-10])  # the index's last record
    res, out = run_ok(cut)
    assert res.exit_code == 0, res.output
    assert "damaged at byte" in res.output
    assert "partial" not in lislam_metadata(out)


def test_truncated_ros2_sqlite_bag(tmp_path: Path) -> None:
    bag = tmp_path / "bag2"
    write_simulation(simulate(Figure8Scenario(duration=1.0)), bag, fmt="ros2-sqlite3")
    db = next(bag.glob("*.db3"))
    db.write_bytes(db.read_bytes()[: db.stat().st_size // 2])
    expect_failure(bag, 3, ("bag2",))


# -- topics and encodings -----------------------------------------------------------------


def test_missing_ambiguous_and_wrong_topics(tmp_path: Path) -> None:
    log = make_log(tmp_path / "a.mcap")
    cfg = tmp_path / "c.yaml"
    cfg.write_text("topics: {imu: /nope}\n")
    expect_failure(log, 3, ("/nope",), ("--config", str(cfg)))
    cfg.write_text("topics: {imu: /landmarks}\n")
    expect_failure(log, 3, ("/landmarks",), ("--config", str(cfg)))
    two = tmp_path / "two.mcap"
    with McapLogWriter(two) as w:
        for topic in ("/imu_a", "/imu_b"):
            s = ImuSample(T0, np.zeros(3), np.array([0.0, 0.0, 9.81]), "imu")
            w.write(topic, typestore.IMU, m.imu_to_msg(s), T0)
    expect_failure(two, 3, ("/imu_a", "/imu_b", "topics.imu"))


def test_unknown_message_encoding(tmp_path: Path) -> None:
    log = tmp_path / "proto.mcap"
    with log.open("wb") as f:
        w = Writer(f)
        w.start(profile="", library="test")
        sid = w.register_schema("sensor_msgs/msg/Imu", "protobuf", b"")
        cid = w.register_channel("/imu", "protobuf", sid)
        sid2 = w.register_schema("lislam_msgs/msg/LandmarkArray", "protobuf", b"")
        cid2 = w.register_channel("/landmarks", "protobuf", sid2)
        for k in range(5):
            w.add_message(cid, log_time=T0 + k, data=b"\x01\x02", publish_time=T0 + k)
            w.add_message(cid2, log_time=T0 + k, data=b"\x01\x02", publish_time=T0 + k)
        w.finish()  # type: ignore[no-untyped-call]
    expect_failure(log, 3, ("proto.mcap", "/imu", "'protobuf' is not supported"))


# -- values -------------------------------------------------------------------------------


def _set(k0: int, value: Any) -> ImuEdit:
    return lambda k, t, g, a: (t, value if k == k0 else g, a)


@pytest.mark.parametrize(
    ("edit", "needle"),
    [
        (_set(50, np.array([np.nan, 0.0, 0.0])), "IMU angular velocity at t=1.500000000 s"),
        (lambda k, t, g, a: (t, g, np.array([np.inf, 0, 0]) if k == 7 else a), "not finite"),
        (_set(50, np.array([1e30, 0.0, 0.0])), "absurd"),
        (lambda k, t, g, a: (t, g, np.array([0, 0, -1e30]) if k == 9 else a), "absurd"),
        (lambda k, t, g, a: (t - 2 * 10**9 if k == 150 else t, g, a), "goes back"),
    ],
)
def test_bad_imu_samples(tmp_path: Path, edit: ImuEdit, needle: str) -> None:
    log = make_log(tmp_path / "imu.mcap", imu=edit)
    expect_failure(log, 3, ("imu.mcap", "/imu", needle))


@pytest.mark.parametrize(
    ("edit", "needle"),
    [
        (lambda j, t, ids, p: (t, ids, p * np.nan if j == 5 else p), "not finite"),
        (lambda j, t, ids, p: (t, ids, p * 1e30 if j == 5 else p), "absurd"),
        (lambda j, t, ids, p: (t, [1, 1, 3, 4] if j == 5 else ids, p), "appears twice"),
    ],
)
def test_bad_detections(tmp_path: Path, edit: FrameEdit, needle: str) -> None:
    log = make_log(tmp_path / "lm.mcap", frame=edit)
    expect_failure(log, 3, ("lm.mcap", "/landmarks", "t=1.500000000 s", needle))


@pytest.mark.parametrize(
    "edit",
    [
        (lambda k, t, g, a: (t - 200_000_000 if k == 150 else t, g, a)),  # within the window
        (lambda k, t, g, a: (t - 10_000_000 if k % 2 else t, g, a)),  # duplicate stamps
        (lambda k, t, g, a: None if 100 < k < 250 else (t, g, a)),  # 1.5 s without IMU
    ],
)
def test_imu_disorder_within_policy_runs(tmp_path: Path, edit: ImuEdit) -> None:
    res, out = run_ok(make_log(tmp_path / "ok.mcap", imu=edit))
    assert res.exit_code == 0, res.output
    xs, lm = estimates(out)
    assert np.all(np.isfinite(xs))
    assert np.abs(xs).max() < 1.0
    assert len(lm) == 4


def test_long_stretch_without_landmarks(tmp_path: Path) -> None:
    log = make_log(
        tmp_path / "dark.mcap", frame=lambda j, t, i, p: None if 5 < j < 28 else (t, i, p)
    )
    res, out = run_ok(log)
    assert res.exit_code == 0, res.output
    xs, _ = estimates(out)
    assert np.all(np.isfinite(xs))


def test_landmark_jumping_100_m_is_gated(tmp_path: Path) -> None:
    """One frame puts landmark 1 100 m away: the gate (observer.gate defaults) rejects it."""
    jump = np.array([[100.0, 0, 0], [0, 0, 0], [0, 0, 0], [0, 0, 0]])
    log = make_log(
        tmp_path / "jump.mcap", frame=lambda j, t, i, p: (t, i, p + jump if j == 15 else p)
    )
    res, out = run_ok(log)
    assert res.exit_code == 0, res.output
    xs, lm = estimates(out)
    assert np.all(np.isfinite(xs))
    assert np.abs(xs).max() < 0.05
    assert np.linalg.norm(lm[1] - LANDMARKS[0]) < 0.05


def test_non_finite_estimate_is_refused(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Whatever the cause, a NaN estimate stops the run before anything is written
    (the numpy reference here, whose steps can be poisoned; the compiled backend's own
    check is tested in tests/test_blockcore.py)."""
    log = make_log(tmp_path / "nan.mcap")
    real = estimator.Estimator.on_imu

    def poisoned(self: Any, sample: ImuSample) -> Any:
        state = real(self, sample)
        if sample.stamp_ns >= T0 + 10**9:
            state.v[0] = np.nan
        return state

    monkeypatch.setattr(estimator.Estimator, "on_imu", poisoned)
    config = tmp_path / "numpy.yaml"
    config.write_text("backend: numpy\n")
    expect_failure(
        log, 3, ("nan.mcap", "/imu", "no longer finite", "t=2.000000000"), ("-c", str(config))
    )


# -- configuration ------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("!!python/object/apply:os.system ['echo pwned']\n", "not valid YAML"),
        ("observer: !!python/object:builtins.dict {}\n", "not valid YAML"),
        ("\x00\x01\x02 binary", "config"),
        ("frames: {transforms: 3}\n", "frames.transforms"),
        ("frames: {imu: [a]}\n", "frames.imu"),
        ("detections: {time_offset: soon}\n", "detections.time_offset"),
        ("detections: {vision_id: name}\n", "detections.vision_id"),
        ("ground_truth: {map_file: missing.yaml}\n", "missing.yaml"),
        ("ground_truth: {colour: red}\n", "ground_truth.colour"),
        ("observer: {gate: {factor: -1}}\n", "observer.gate"),
        ("observer: {bias: {k_tilt: fast}}\n", "observer.bias.k_tilt"),
        ("observer: {gains: {k_R: 0}}\n", "k_R"),
        ("reorder_window: -1\n", "reorder_window"),
        ("reorder_window: .nan\n", "reorder_window"),
    ],
)
def test_bad_config(tmp_path: Path, text: str, needle: str) -> None:
    log = make_log(tmp_path / "a.mcap", seconds=0.5)
    cfg = tmp_path / "bad.yaml"
    cfg.write_text(text, encoding="utf-8")
    names = (needle,) if "map_file" in text else (str(cfg), needle)  # the map file's path
    expect_failure(log, 2, names, ("--config", str(cfg)))


# -- outputs ------------------------------------------------------------------------------


def test_output_errors(tmp_path: Path) -> None:
    log = make_log(tmp_path / "a.mcap", seconds=0.5)
    before = sha(log)
    plain = tmp_path / "file.txt"
    plain.write_text("x")
    for out, code, needle in (
        (plain / "out.mcap", 4, "does not exist"),  # a directory that is a regular file
        (tmp_path / "no" / "such" / "out.mcap", 4, "does not exist"),
        (log, 4, "refusing to overwrite the input"),
        (plain, 4, "exists"),
    ):
        res = run(["run", str(log), "-o", str(out)])
        assert res.exit_code == code, res.output
        assert needle in res.output, res.output
        assert res.output.count("\n") == 1
    assert plain.read_text() == "x"
    res = run(["run", str(log), "-o", str(log), "--force"])
    assert res.exit_code == 4
    assert "refusing" in res.output
    assert sha(log) == before


def test_interrupt_and_crash_mid_run_leave_nothing(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    log = make_log(tmp_path / "a.mcap")
    out = tmp_path / "out.mcap"
    monkeypatch.setattr(reorder, "BLOCK_EVENTS", 64)  # several blocks
    real = blocks.BlockRun.process
    calls = {"n": 0}

    def fail(exc: BaseException) -> Callable[..., None]:
        def process(self: Any, block: Any) -> None:
            calls["n"] += 1
            if calls["n"] == 2:  # the second block: the first one is written already
                raise exc
            real(self, block)

        return process

    monkeypatch.setattr(blocks.BlockRun, "process", fail(KeyboardInterrupt()))
    res = run(["run", str(log), "-o", str(out)])
    assert res.exit_code == 130
    assert "interrupted" in res.output
    assert not out.exists()
    assert not list(tmp_path.glob(".*.tmp-*"))

    calls["n"] = 0
    monkeypatch.setattr(blocks.BlockRun, "process", fail(RuntimeError("boom")))
    monkeypatch.setattr("sys.argv", ["lislam", "run", str(log), "-o", str(out)])
    with pytest.raises(SystemExit) as info:
        cli.main()
    assert info.value.code == 70
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert "internal error: RuntimeError: boom" in err
    assert not out.exists()
    assert not list(tmp_path.glob(".*.tmp-*"))


# -- security -----------------------------------------------------------------------------


def test_no_pickle_and_only_safe_yaml() -> None:
    package = Path(pipeline.__file__).parent.parent
    for source in package.rglob("*.py"):
        text = source.read_text(encoding="utf-8")
        for forbidden in ("import pickle", "pickle.", "yaml.load(", "yaml.unsafe_load", "marshal."):
            assert forbidden not in text, (source, forbidden)
