"""``run.groundtruth.TruthAssembler`` for pose topics, many poses at a time (``lislam run``).

The same truth — ``R_WI = R_WB R_BI``, ``x_WI = x_WB + R_WB t_BI``, the velocity from a
velocity topic at the pose's stamp (plus the lever arm) or from central differences
across at most ``MAX_DIFFERENCE_GAP_NS``, a repeated or older stamp dropped (the first
pose wins) — computed with numpy for every pose buffered since the last call. Poses are
completed one pose late, as by the assembler; a velocity may arrive after its pose, up
to that completion. Tests compare the two on the same inputs.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from lislam_cli.core import so3
from lislam_cli.core.frames import Transform
from lislam_cli.run.groundtruth import MAX_DIFFERENCE_GAP_NS, MAX_PENDING_VELOCITIES

__all__ = ["PoseBatcher", "TruthArrays", "rotations_from_quaternions"]

Array = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class TruthArrays:
    """The IMU's truth at ``stamps`` (k,): ``R`` (k, 3, 3), ``v`` and ``x`` (k, 3)."""

    stamps: NDArray[np.int64]
    R: Array
    v: Array
    x: Array

    @staticmethod
    def empty() -> TruthArrays:
        return TruthArrays(
            np.zeros(0, np.int64), np.zeros((0, 3, 3)), np.zeros((0, 3)), np.zeros((0, 3))
        )

    def __len__(self) -> int:
        return len(self.stamps)


def rotations_from_quaternions(q: Array) -> Array:
    """``so3.from_quaternion_xyzw`` of every row of ``q`` (k, 4), same rounding."""
    x, y, z, w = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    s = 2.0 / (x * x + y * y + z * z + w * w)
    R = np.empty((len(q), 3, 3))
    R[:, 0, 0] = 1.0 - s * (y * y + z * z)
    R[:, 0, 1] = s * (x * y - z * w)
    R[:, 0, 2] = s * (x * z + y * w)
    R[:, 1, 0] = s * (x * y + z * w)
    R[:, 1, 1] = 1.0 - s * (x * x + z * z)
    R[:, 1, 2] = s * (y * z - x * w)
    R[:, 2, 0] = s * (x * z - y * w)
    R[:, 2, 1] = s * (y * z + x * w)
    R[:, 2, 2] = 1.0 - s * (x * x + y * y)
    return R


@dataclass
class PoseBatcher:
    """Buffered body poses (and velocities) in, the IMU's truth out (see module doc)."""

    velocity_topic: bool
    body_to_imu: Transform = field(default_factory=Transform.identity)
    without_velocity: int = 0
    # poses since the last completion: single ones (``add_pose``) and arrays (``add_poses``),
    # in arrival order as parts; position and quaternion x, y, z, qx, qy, qz, qw
    _t: list[int] = field(default_factory=list)
    _pose: list[tuple[float, ...]] = field(default_factory=list)
    _t_parts: list[NDArray[np.int64]] = field(default_factory=list)
    _pose_parts: list[Array] = field(default_factory=list)
    _pending: int = 0
    _first: int | None = None
    _velocities: dict[int, Sequence[float]] = field(default_factory=dict)
    # the last accepted poses (at most two): stamps, R_WB, R_WI, x_WI; the last one is
    # not completed yet
    _ctx_t: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, np.int64))
    _ctx_Rb: Array = field(default_factory=lambda: np.zeros((0, 3, 3)))
    _ctx_R: Array = field(default_factory=lambda: np.zeros((0, 3, 3)))
    _ctx_x: Array = field(default_factory=lambda: np.zeros((0, 3)))

    @property
    def pending(self) -> int:
        """Poses buffered since the last :meth:`complete`."""
        return self._pending

    @property
    def first_pending_ns(self) -> int | None:
        return self._first

    def add_pose(self, stamp_ns: int, values: tuple[float, ...]) -> None:
        """A body pose: position and quaternion (x, y, z, w), finite, not zero."""
        if self._first is None:
            self._first = stamp_ns
        self._t.append(stamp_ns)
        self._pose.append(values)
        self._pending += 1

    def add_poses(self, stamps: NDArray[np.int64], values: Array) -> None:
        """Body poses: rows of ``values`` (k, 7) as :meth:`add_pose`'s."""
        if not len(stamps):
            return
        self._singles_to_parts()
        if self._first is None:
            self._first = int(stamps[0])
        self._t_parts.append(np.asarray(stamps, dtype=np.int64))
        self._pose_parts.append(np.asarray(values, dtype=np.float64).reshape(-1, 7))
        self._pending += len(stamps)

    def _singles_to_parts(self) -> None:
        if self._t:
            self._t_parts.append(np.array(self._t, dtype=np.int64))
            self._pose_parts.append(np.array(self._pose, dtype=np.float64).reshape(-1, 7))
            self._t, self._pose = [], []

    def add_velocities(self, stamps: NDArray[np.int64], values: Array) -> None:
        """Velocities: rows of ``values`` (k, 3), as :meth:`add_velocity`'s."""
        if len(self._velocities) + len(stamps) <= MAX_PENDING_VELOCITIES:  # nothing dropped
            self._velocities.update(zip(stamps.tolist(), values.tolist(), strict=True))
            return
        for stamp, v in zip(stamps.tolist(), values.tolist(), strict=True):
            self.add_velocity(stamp, (v[0], v[1], v[2]))

    def add_velocity(self, stamp_ns: int, v: tuple[float, float, float]) -> None:
        """The body's world-frame velocity at ``stamp_ns`` (the latest one counts)."""
        self._velocities[stamp_ns] = v
        while len(self._velocities) > MAX_PENDING_VELOCITIES:
            del self._velocities[next(iter(self._velocities))]

    def complete(self, final: bool = False) -> TruthArrays:
        """The truth of every pose completed since the last call (all of them if final)."""
        self._singles_to_parts()
        parts_t, parts_pose = self._t_parts, self._pose_parts
        self._t_parts, self._pose_parts, self._pending, self._first = [], [], 0, None
        if len(parts_t) == 1:
            t_new, vals = parts_t[0], parts_pose[0]
        elif parts_t:
            t_new, vals = np.concatenate(parts_t), np.concatenate(parts_pose)
        else:
            t_new, vals = np.zeros(0, dtype=np.int64), np.zeros((0, 7))
        last = int(self._ctx_t[-1]) if len(self._ctx_t) else -(2**63)
        if len(t_new):
            before = np.maximum.accumulate(np.concatenate([[last], t_new[:-1]]))
            keep = t_new > before  # a repeated or older stamp: the first pose wins
            t_new, vals = t_new[keep], vals[keep]
        Rb_new = rotations_from_quaternions(vals[:, 3:])
        T = self.body_to_imu
        identity = not np.any(T.rotation != np.eye(3)) and not np.any(T.translation)
        if identity:
            R_new, x_new = Rb_new, vals[:, :3].copy()
        else:
            R_new = Rb_new @ T.rotation
            x_new = vals[:, :3] + Rb_new @ T.translation
        t = np.concatenate([self._ctx_t, t_new])
        Rb = np.concatenate([self._ctx_Rb, Rb_new])
        R = np.concatenate([self._ctx_R, R_new])
        x = np.concatenate([self._ctx_x, x_new])
        start = len(self._ctx_t) - 1 if len(self._ctx_t) else 0
        stop = len(t) if final else len(t) - 1
        keep_from = max(len(t) - 2, 0)
        if final:
            self._ctx_t, self._ctx_Rb = np.zeros(0, np.int64), np.zeros((0, 3, 3))
            self._ctx_R, self._ctx_x = np.zeros((0, 3, 3)), np.zeros((0, 3))
        else:
            self._ctx_t, self._ctx_Rb = t[keep_from:], Rb[keep_from:]
            self._ctx_R, self._ctx_x = R[keep_from:], x[keep_from:]
        if stop <= start:
            return TruthArrays.empty()
        idx = np.arange(start, stop)
        v, ok = self._velocity(idx, t, Rb, x)
        self.without_velocity += int(np.count_nonzero(~ok))
        if self._velocities:
            done = int(t[stop - 1])
            for s in [s for s in self._velocities if s <= done]:
                del self._velocities[s]
        sel = idx[ok]
        return TruthArrays(t[sel], R[sel], v[ok], x[sel])

    def _neighbours(self, idx: NDArray[np.int64], t: NDArray[np.int64]) -> NDArray[np.bool_]:
        """Whether pose ``idx`` has a predecessor and successor within the gap."""
        n = len(t)
        has = (idx >= 1) & (idx + 1 < n)
        prev = np.where(has, idx - 1, 0)
        nxt = np.where(has, idx + 1, 0)
        gap = MAX_DIFFERENCE_GAP_NS
        near = (t[idx] - t[prev] <= gap) & (t[nxt] - t[idx] <= gap)
        return has & near

    def _velocity(
        self, idx: NDArray[np.int64], t: NDArray[np.int64], Rb: Array, x: Array
    ) -> tuple[Array, NDArray[np.bool_]]:
        near = self._neighbours(idx, t)
        prev, nxt = np.maximum(idx - 1, 0), np.minimum(idx + 1, len(t) - 1)
        if not self.velocity_topic:
            dt = (t[nxt] - t[prev]).astype(np.float64) * 1e-9
            with np.errstate(invalid="ignore", divide="ignore"):
                v = (x[nxt] - x[prev]) / np.where(near, dt, 1.0)[:, None]
            return v, near
        v = np.zeros((len(idx), 3))
        found = list(map(self._velocities.get, t[idx].tolist()))
        ok = np.fromiter((f is not None for f in found), dtype=np.bool_, count=len(found))
        if ok.any():
            v[ok] = np.array([f for f in found if f is not None], dtype=np.float64)
        lever = self.body_to_imu.translation
        if float(np.linalg.norm(lever)) > 0.0:
            ok &= near
            for j in np.flatnonzero(ok).tolist():
                k = int(idx[j])
                a, c = k - 1, k + 1
                dt = (t[c] - t[a]) * 1e-9
                omega = so3.log(Rb[c] @ Rb[a].T) / dt
                v[j] = v[j] + np.cross(omega, Rb[k] @ lever)
        return v, ok
