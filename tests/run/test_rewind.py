"""``handover.start: log``: the hand-over's estimate carried back (``run.rewind``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from numpy.typing import NDArray

from lislam_cli.config.runconfig import RunConfig, config_from_dict
from lislam_cli.core import so3
from lislam_cli.core.events import LandmarkFrame
from lislam_cli.errors import ConfigError
from lislam_cli.inekf import compiled
from lislam_cli.inekf.blocks import InekfStart
from lislam_cli.inekf.filter import HandoverSettings, InekfSettings, InekfState
from lislam_cli.inekf.star import StarSettings
from lislam_cli.observer.blocks import BlockEstimator
from lislam_cli.observer.initial import InitialEstimate
from lislam_cli.run.handover import HandoverBlockEstimator
from lislam_cli.run.pipeline import run_log
from lislam_cli.run.rewind import attitudes, carry_back
from lislam_cli.sim.scenarios import Figure8Scenario, simulate
from lislam_cli.sim.write import write_simulation
from tests.inekf.helpers import blocks_of

Array = NDArray[np.float64]

G = np.array([0.0, 0.0, -9.81])
B_G, B_A = np.array([0.01, -0.02, 0.005]), np.array([0.1, -0.05, 0.2])
T0 = 1_000_000_000
DT = 5_000_000  # 200 Hz


class Flight:
    """An exact flow of held inputs (the filter's and the carry-back's model): IMU samples,
    the true state at every stamp, a map and frames between the samples."""

    def __init__(self, k: int = 400, seed: int = 1) -> None:
        rng = np.random.default_rng(seed)
        self.stamps = T0 + DT * np.arange(k, dtype=np.int64)
        t = np.arange(k) * DT * 1e-9
        w = np.stack([0.8 * np.sin(t), 0.5 * np.cos(1.3 * t), 0.3 + 0 * t], axis=1)
        a = np.stack([np.cos(t), 0.5 * np.sin(2 * t), 9.81 + 0.3 * np.sin(t)], axis=1)
        self.imu = np.concatenate([w + B_G, a + B_A], axis=1)  # measured: biased
        self.R0 = so3.exp(np.array([0.1, -0.2, 0.7]))
        self.v0, self.x0 = np.array([1.0, -0.5, 0.2]), np.array([0.3, 0.1, 1.0])
        self.w, self.a = w, a
        self.p = rng.uniform(-3.0, 3.0, (12, 3)) + np.array([0.0, 0.0, 2.0])
        self.ids = np.arange(100, 112, dtype=np.int64)

    def at(self, stamp: int) -> tuple[Array, Array, Array]:
        """The true ``R, v, x`` at ``stamp`` (the input held from each sample's stamp)."""
        R, v, x = self.R0, self.v0.copy(), self.x0.copy()
        for j, s in enumerate(self.stamps.tolist()):
            end = min(int(self.stamps[j + 1]) if j + 1 < len(self.stamps) else stamp, stamp)
            if end <= s:
                break
            h = (end - s) * 1e-9
            phi = self.w[j] * h
            v, x = (
                v + (R @ (so3.gamma1(phi) @ self.a[j])) * h + G * h,
                x + v * h + (R @ (so3.gamma2(phi) @ self.a[j])) * h * h + G * (0.5 * h * h),
            )
            R = R @ so3.exp(phi)
        return R, v, x

    def frames(self, every: int = 10, offset: int = 2_000_000) -> tuple[LandmarkFrame, ...]:
        out = []
        for s in self.stamps[::every].tolist():
            R, _, x = self.at(s + offset)
            y = (self.p - x) @ R  # R^T (p - x), row by row
            out.append(LandmarkFrame(s + offset, self.ids.copy(), y))
        return tuple(out)

    def handed(self, end: int, ids: NDArray[np.int64] | None = None) -> InekfStart:
        R, v, x = self.at(end)
        ids = self.ids if ids is None else ids
        p = self.p[np.isin(self.ids, ids)]
        P = np.eye(15 + 3 * len(ids)) * 0.01
        state = InekfState(end, R, v, x, B_G.copy(), B_A.copy(), ids.copy(), p, P)
        return InekfStart(state, np.zeros(6), end, 0.0)


def test_the_gyro_carries_the_attitude_back_exactly() -> None:
    f = Flight(k=300)
    end = int(f.stamps[-1]) + 3_000_000
    R_end, _, _ = f.at(end)
    back = attitudes(R_end, end, f.stamps, f.imu[:, :3], B_G)
    for j in (0, 77, 299):
        np.testing.assert_allclose(back[j], f.at(int(f.stamps[j]))[0], rtol=0, atol=1e-11)


def test_the_start_carried_back_is_the_truth_on_an_exact_flight() -> None:
    f = Flight()
    end = int(f.stamps[-1]) + 1_000_000
    s = carry_back(f.handed(end), f.stamps, f.imu, f.frames(), G, 0.54).state
    assert s.stamp_ns == T0
    np.testing.assert_allclose(s.R, f.R0, rtol=0, atol=1e-9)
    np.testing.assert_allclose(s.x, f.x0, rtol=0, atol=1e-7)
    np.testing.assert_allclose(s.v, f.v0, rtol=0, atol=1e-6)
    np.testing.assert_array_equal(s.ids, f.ids)
    np.testing.assert_allclose(s.b_g, B_G)


def test_only_verified_landmarks_stay_and_the_start_waits_for_them() -> None:
    f = Flight()
    frames = list(f.frames())
    # the first five frames see two landmarks that will not be verified
    early = [LandmarkFrame(fr.stamp_ns, f.ids[:2], fr.positions[:2]) for fr in frames[:5]]
    frames = early + frames[5:]
    end = int(f.stamps[-1])
    verified = frozenset(int(i) for i in f.ids[2:])
    start = carry_back(f.handed(end), f.stamps, f.imu, tuple(frames), G, 0.54, verified)
    s = start.state
    assert s.ids.tolist() == f.ids[2:].tolist()
    assert s.P.shape == (15 + 3 * 10, 15 + 3 * 10)
    # the last IMU sample at or before the first frame with verified landmarks
    first = frames[5].stamp_ns
    assert s.stamp_ns == int(f.stamps[f.stamps <= first][-1])
    R, v, x = f.at(s.stamp_ns)
    np.testing.assert_allclose(s.R, R, rtol=0, atol=1e-9)
    np.testing.assert_allclose(s.x, x, rtol=0, atol=1e-7)
    np.testing.assert_allclose(s.v, v, rtol=0, atol=1e-6)
    np.testing.assert_array_equal(s.p, f.p[2:])


def test_the_start_is_a_configured_choice() -> None:
    assert RunConfig().handover.start == "frame"
    assert "handover" not in RunConfig().as_dict()  # the default's metadata as before
    info = config_from_dict({"observer": {"gains": "information"}})
    assert "start" not in info.as_dict()["handover"]
    log = config_from_dict({"observer": {"gains": "information"}, "handover": {"start": "log"}})
    assert log.handover.start == "log"
    assert log.as_dict()["handover"]["start"] == "log"
    assert config_from_dict(log.as_dict()).handover == log.handover  # round trip
    with pytest.raises(ConfigError, match=r"handover\.start"):
        config_from_dict({"handover": {"start": "middle"}})
    with pytest.raises(ConfigError, match=r"handover\.start"):
        HandoverSettings(start="middle")


@pytest.mark.skipif(not compiled.HAVE_NUMBA, reason="numba not installed")
def test_before_a_preset_start_it_is_the_observer_then_the_filter() -> None:
    events = list(simulate(Figure8Scenario(duration=3.0, seed=2)).events())
    blocks = blocks_of(events, 700)
    observer = RunConfig().observer
    t_s = int(blocks[1].imu_stamps[5])
    obs = BlockEstimator(observer, InitialEstimate(), "numba")
    for block in blocks[:2]:
        obs.run(block)
    s, held, last = obs.state()
    assert held is not None
    state = InekfState(
        t_s, s.R, s.v, s.x, s.b_g, s.b_a, s.ids, s.p, np.eye(15 + 3 * len(s.ids)) * 0.01
    )
    start = InekfStart(state, held, last)
    hand = HandoverBlockEstimator(
        observer, InekfSettings(), HandoverSettings(), InitialEstimate(), "numba",
        StarSettings(), start,
    )  # fmt: skip
    ref = BlockEstimator(observer, InitialEstimate(), "numba")
    a, b = hand.run(blocks[0]), ref.run(blocks[0])
    np.testing.assert_array_equal(a.imu_x, b.imu_x)  # the observer's before the start
    assert hand.events == []
    a = hand.run(blocks[1])
    assert hand.active == "information"
    assert hand.events[0].stamp_ns == t_s
    k = int(np.searchsorted(blocks[1].imu_stamps, t_s))
    np.testing.assert_allclose(a.imu_x[k], s.x, rtol=0, atol=1e-12)  # the preset start
    for block in blocks[2:]:
        assert np.isfinite(hand.run(block).imu_x).all()


@pytest.mark.skipif(not compiled.HAVE_NUMBA, reason="numba not installed")
def test_a_run_from_180_degrees_off_starts_the_filter_early(tmp_path: Path) -> None:
    log = tmp_path / "f8.mcap"
    write_simulation(simulate(Figure8Scenario(duration=12.0, seed=3)), log)
    flipped = {"attitude": {"quaternion_xyzw": [1.0, 0.0, 0.0, 0.0]}}
    base = {"observer": {"gains": "information"}, "smoother": False, "initial": flipped}
    cfg = config_from_dict({**base, "handover": {"start": "log", "min_dof": 300}})
    result = run_log(log, tmp_path / "out.mcap", cfg)
    assert len(result.estimator_notes) == 1
    note = result.estimator_notes[0]
    assert "carried back" in note
    stamp = int(note.split(" at ")[1].split(" ns")[0])
    frame = run_log(log, tmp_path / "frame.mcap", config_from_dict(
        {**base, "handover": {"min_dof": 300}}))  # fmt: skip
    handed = int(frame.estimator_notes[0].split(" at ")[1].split(" ns")[0])
    assert stamp < handed  # the filter starts before the frame where the test passed
