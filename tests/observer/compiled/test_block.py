"""The compiled block loop called directly: its grouped arguments and return codes."""

from __future__ import annotations

import numpy as np
import pytest

from lislam_cli.config.runconfig import RunConfig
from lislam_cli.core import jit
from lislam_cli.core.events import EventKind
from lislam_cli.observer.compiled import block, correct

pytestmark = pytest.mark.skipif(not jit.HAVE_NUMBA, reason="numba not installed")

SETTINGS = RunConfig().observer
IMU, QUERY, FRAME = int(EventKind.IMU), int(EventKind.TRUTH), int(EventKind.FRAME)


def _args(
    kinds: list[int], entry: list[int], y: np.ndarray, position: float = 0.0
) -> tuple[block.BlockEvents, block.BlockState, block.BlockOutput, np.ndarray]:
    """Two IMU samples at 0 and 10 ms, a query at 5 ms and one frame at 10 ms of
    ``len(y)`` new landmarks, in the order ``kinds``/``entry``."""
    m = len(y)
    events = block.BlockEvents(
        np.array(kinds, np.int8), np.array(entry, np.int64),
        np.array([0, 10_000_000], np.int64), np.zeros((2, 3)), np.tile([0.0, 0.0, 9.81], (2, 1)),
        np.array([5_000_000], np.int64), np.array([10_000_000], np.int64),
        np.array([True]), np.array([0, m], np.int64), np.arange(m, dtype=np.int64),
        np.ones(m, np.bool_), y, np.array([m], np.int64), np.array([0, m], np.int64),
    )  # fmt: skip
    state = block.BlockState(
        np.eye(3), np.zeros(3), np.array([position, 0.0, 0.0]), np.zeros((m, 3)), np.zeros(6),
        np.zeros(m, np.int64), np.zeros(m, np.bool_), np.zeros(1), np.zeros((3, 3)),
        np.zeros(6), np.zeros(4, np.int64),
    )  # fmt: skip
    out = block.BlockOutput(
        np.zeros((2, 3, 3)), np.zeros((2, 3)), np.zeros((2, 3)), np.zeros((1, 3, 3)),
        np.zeros((1, 3)), np.zeros((1, 3)), np.zeros(1, np.bool_), np.full(1, -1, np.int64),
        np.zeros((m, 3)), np.ones(m, np.bool_), np.zeros(1, np.bool_), np.zeros((1, 3)),
        np.zeros(1), np.zeros(1, np.int64), np.zeros((1, 6)), np.zeros((m, 3)),
        np.zeros(1, np.int64),
    )  # fmt: skip
    params = correct.pack_params(SETTINGS)
    return events, state, out, params


def _run(
    events: block.BlockEvents,
    state: block.BlockState,
    out: block.BlockOutput,
    params: np.ndarray,
    settings_d: np.ndarray | None = None,
) -> int:
    d = SETTINGS.gravity.d if settings_d is None else settings_d
    status: int = block.block_kernel()(events, state, params, d, SETTINGS.gravity.vector, 0.1, out)
    return status


def test_a_block_runs_and_fills_the_outputs() -> None:
    y = np.array([[1.0, 0.0, 0.0], [0.0, 2.0, 0.0]])
    events, state, out, params = _args([IMU, QUERY, IMU, FRAME], [0, 0, 1, 0], y)
    assert _run(events, state, out, params) == 0
    assert out.query_valid.tolist() == [True]
    assert out.query_frame.tolist() == [-1]  # before the frame
    assert out.state_stamp.tolist() == [10_000_000]
    assert out.h[0] == pytest.approx(0.01)
    assert out.has_r.tolist() == [True]
    assert state.clock.tolist() == [10_000_000, 10_000_000, 1, 1]
    # hovering at rest: the landmarks stay where they were first seen, the map snapshot too
    np.testing.assert_allclose(out.snap, y, atol=1e-9)
    np.testing.assert_allclose(state.p, y, atol=1e-9)
    assert state.elapsed[0] == pytest.approx(0.01)


def test_a_query_before_the_first_imu_sample_is_not_valid() -> None:
    y = np.zeros((0, 3))
    events, state, out, params = _args([QUERY, IMU, IMU, FRAME], [0, 0, 1, 0], y)
    assert _run(events, state, out, params) == 0
    assert out.query_valid.tolist() == [False]


def test_inadmissible_gains_return_1_at_the_frame() -> None:
    y = np.array([[1.0, 0.0, 0.0], [0.0, 2.0, 0.0]])
    events, state, out, params = _args([IMU, QUERY, IMU, FRAME], [0, 0, 1, 0], y + 0.1)
    params[correct.P_FORM] = 0.0  # the SUM form
    params[correct.P_K_X], params[correct.P_K_P] = -2.0, 3.0  # k_p + 2 k_x < 0
    assert _run(events, state, out, params) == correct.STATUS_INADMISSIBLE
    assert out.fail.tolist() == [3]


def test_a_non_finite_estimate_returns_2_at_the_event() -> None:
    y = np.array([[1.0, 0.0, 0.0]])
    events, state, out, params = _args([IMU, QUERY, IMU, FRAME], [0, 0, 1, 0], y, float("nan"))
    assert _run(events, state, out, params) == 2
    assert out.fail.tolist() == [0]  # the first IMU sample
