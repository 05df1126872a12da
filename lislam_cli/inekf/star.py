"""The observer's gains from information: the invariant EKF with a star covariance.

Same state, error coordinates and equations as :mod:`.filter` (``e = (xi_R, xi_v, xi_x,
zeta_g, zeta_a, e_1..e_n)``, ``e_i = p_i - p^_i``: landmark errors constant during
propagation), but the covariance keeps only the robot block ``P`` (15x15), one cross
block ``C_i`` (15x3) and one block ``D_i`` (3x3) per landmark: **no landmark-landmark
blocks are stored**. They are taken as those of landmarks conditionally independent
given the robot (a tree, the robot at its centre): ``cov(e_i, e_j) = C_i^T P^-1 C_j``.
That model is exact when landmarks are mapped (``e_new = F e_r - R^ n`` depends on the
robot alone) and is kept exactly by an update; propagation is where it approximates:
the dense filter keeps ``cov(e_i, e_j)`` while the tree's ``C_i^T (P + Q)^-1 C_j``
(after ``P <- Phi (P + Q) Phi^T``, ``C <- Phi C``) loses the part the process noise hides.

* A frame is applied one detection at a time: the Kalman update of the joint ``(robot,
  landmark i)`` (18x18, Joseph's form), then every other landmark through the tree,
  ``e_j = G_j e_r + w_j`` with ``G_j = C_j^T P^-1`` and ``w_j`` untouched by the
  detection: ``C_j <- P' G_j^T``, ``D_j <- D_j - G_j C_j + G_j P' G_j^T``, mean shift
  ``G_j delta_r`` (retracted on the group as the dense filter's). That is ``O(n)`` per
  detection (``n`` landmarks), with ``15 x 3`` work per landmark: no ``n x n`` matrix.
* Propagation moves every ``C_j`` by the same ``Phi``: the product ``M`` of the
  transitions since the last frame is kept, ``C_j = M C_j_stored``, and applied to the
  stored blocks once per frame (``flush``): an IMU sample costs the same for any ``n``.

A detection can be gated by its Mahalanobis distance, ``z^T S^-1 z <= chi2_q(3)`` (``q``:
:attr:`StarSettings.gate`, a probability; 1, the default, is no gate: gating at
``q = 1 - 1e-12`` rejected the right detections while the estimate converged and made a
still robot drift 0.67 m in a minute, test log of ``tests/inekf/test_star.py``).

With one landmark the filter is the dense one; with several, while the dense filter's
joint is such a tree (landmarks mapped together and updated with no propagation
between), it equals the dense filter applied one detection at a time (tests).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from lislam_cli.core import so3
from lislam_cli.errors import ConfigError, ObserverError
from lislam_cli.inekf.filter import (
    ROBOT,
    InekfCorrection,
    InekfSettings,
    InekfState,
    flow,
    process_noise,
)
from lislam_cli.inekf.filter import initial_state as dense_initial
from lislam_cli.observer.reference import require_unique_ids

__all__ = [
    "GAUGE_STD",
    "StarSettings",
    "StarState",
    "chi2_3",
    "correct",
    "fix_gauge",
    "from_dense",
    "initial_state",
    "propagate",
    "to_dense",
]

Array = NDArray[np.float64]
IdArray = NDArray[np.int64]


#: [m] and [rad]: the standard deviation given to the gauge of a start, its position and
#: its yaw about gravity (unobservable: they define the world frame, they are not errors).
GAUGE_STD = 1e-3


def fix_gauge(P: Array, up: Array) -> Array:
    """``P`` (robot rows first) with the gauge's variances set to ``GAUGE_STD^2``: the
    position block, and the attitude about ``up`` (the unit vector along gravity), whose
    correlations with everything are removed."""
    out = P.copy()
    u = np.asarray(up, dtype=np.float64) / np.linalg.norm(up)
    keep = np.eye(3) - np.outer(u, u)  # the tilt part of xi_R
    T = np.eye(len(P))
    T[0:3, 0:3] = keep
    T[6:9, 6:9] = 0.0
    out = T @ out @ T.T
    out[0:3, 0:3] += GAUGE_STD**2 * np.outer(u, u)
    out[6:9, 6:9] += GAUGE_STD**2 * np.eye(3)
    return _sym(out)


def chi2_3(q: float) -> float:
    """The ``q`` quantile of chi-square with 3 degrees of freedom (exact: bisection on
    ``P(3/2, x/2)``, the regularised lower incomplete gamma function)."""

    def cdf(x: float) -> float:
        s = math.sqrt(x / 2.0)
        return math.erf(s) - 2.0 * s * math.exp(-x / 2.0) / math.sqrt(math.pi)

    lo, hi = 0.0, 1.0
    while cdf(hi) < q:
        hi *= 2.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if cdf(mid) < q else (lo, mid)
    return 0.5 * (lo + hi)


@dataclass(frozen=True)
class StarSettings:
    """The noise model (:class:`.filter.InekfSettings`: one source) and the gate."""

    noise: InekfSettings = field(default_factory=InekfSettings)
    gate: float = 1.0  # probability of chi-square(3) a detection must be within; 1: no gate

    def __post_init__(self) -> None:
        g = self.gate
        if isinstance(g, bool) or not (math.isfinite(g) and 0.0 < g <= 1.0):
            raise ConfigError(f"information.gate must be a probability in (0, 1], got {g!r}")


@dataclass(frozen=True, eq=False)
class StarState:
    """The estimate and the star covariance: ``P`` (15x15), ``C[j]`` (15x3, stored: the
    cross block is ``M @ C[j]``) and ``D[j]`` (3x3) of landmark ``ids[j]``."""

    stamp_ns: int
    R: Array
    v: Array
    x: Array
    b_g: Array
    b_a: Array
    ids: IdArray
    p: Array
    P: Array
    C: Array  # (n, 15, 3)
    D: Array  # (n, 3, 3)
    M: Array  # (15, 15)

    def landmark_index(self) -> dict[int, int]:
        """Map from landmark id to its row in ``p``."""
        return {int(i): j for j, i in enumerate(self.ids)}

    def cross(self, j: int) -> Array:
        """The cross block ``cov(robot error, e_j)`` (15x3)."""
        out: Array = self.M @ self.C[j]
        return out


def from_dense(s: InekfState) -> StarState:
    """The star part of a dense state (landmark-landmark blocks dropped)."""
    n = len(s.ids)
    C, D = np.zeros((n, ROBOT, 3)), np.zeros((n, 3, 3))
    for j in range(n):
        b = slice(ROBOT + 3 * j, ROBOT + 3 * j + 3)
        C[j], D[j] = s.P[:ROBOT, b], s.P[b, b]
    return StarState(
        s.stamp_ns, s.R.copy(), s.v.copy(), s.x.copy(), s.b_g.copy(), s.b_a.copy(),
        s.ids.copy(), s.p.copy(), s.P[:ROBOT, :ROBOT].copy(), C, D, np.eye(ROBOT),
    )  # fmt: skip


def to_dense(s: StarState) -> InekfState:
    """The dense state, landmark-landmark blocks those of the tree,
    ``C_i^T P^-1 C_j`` (``O(n^2)``: tests)."""
    n = len(s.ids)
    P = np.zeros((ROBOT + 3 * n, ROBOT + 3 * n))
    P[:ROBOT, :ROBOT] = s.P
    C = np.hstack([s.cross(j) for j in range(n)]) if n else np.zeros((ROBOT, 0))
    P[:ROBOT, ROBOT:] = C
    P[ROBOT:, :ROBOT] = C.T
    P[ROBOT:, ROBOT:] = C.T @ np.linalg.solve(s.P, C)
    for j in range(n):
        b = slice(ROBOT + 3 * j, ROBOT + 3 * j + 3)
        P[b, b] = s.D[j]
    return InekfState(
        s.stamp_ns, s.R.copy(), s.v.copy(), s.x.copy(), s.b_g.copy(), s.b_a.copy(),
        s.ids.copy(), s.p.copy(), P,
    )  # fmt: skip


def initial_state(
    stamp_ns: int,
    settings: StarSettings,
    R: Array | None = None,
    v: Array | None = None,
    x: Array | None = None,
    b_g: Array | None = None,
    b_a: Array | None = None,
) -> StarState:
    """The estimate without landmarks, ``P = diag(initial_std^2)`` with the gauge fixed
    (:func:`fix_gauge`: the start's position and yaw define the world frame)."""
    s = from_dense(dense_initial(stamp_ns, settings.noise, R, v, x, b_g, b_a))
    return replace(s, P=fix_gauge(s.P, settings.noise.gravity.vector))


def propagate(
    state: StarState, gyro: Array, accel: Array, stamp_ns: int, settings: StarSettings
) -> StarState:
    """Propagate to ``stamp_ns`` (input held): the mean as :func:`.filter.propagate`,
    ``P <- Phi (P + Q) Phi^T``, ``M <- Phi M`` (every cross block at once)."""
    if stamp_ns < state.stamp_ns:
        raise ObserverError(f"cannot propagate backwards from {state.stamp_ns} ns to {stamp_ns} ns")
    h = (stamp_ns - state.stamp_ns) * 1e-9
    if h == 0.0:
        return state
    R1, v1, x1, Phi = flow(state, gyro, accel, h, settings.noise.gravity.vector)
    Q = process_noise(state.v, state.x, h, settings.noise.imu)
    P = _sym(Phi @ (state.P + Q) @ Phi.T)
    return replace(state, stamp_ns=stamp_ns, R=R1, v=v1, x=x1, P=P, M=Phi @ state.M)


def _sym(A: Array) -> Array:
    out: Array = 0.5 * (A + A.T)
    return out


def _hats(w: Array) -> Array:
    """``hat`` of every row of ``w`` (n, 3) -> (n, 3, 3)."""
    out = np.zeros((len(w), 3, 3))
    out[:, 0, 1], out[:, 0, 2], out[:, 1, 2] = -w[:, 2], w[:, 1], -w[:, 0]
    out[:, 1, 0], out[:, 2, 0], out[:, 2, 1] = w[:, 2], -w[:, 1], w[:, 0]
    return out


def _robot_rows(p: Array) -> Array:
    """``H_r`` (3x15) of a detection of the landmark at ``p``: ``p x xi_R - xi_x``."""
    H = np.zeros((3, ROBOT))
    H[:, 0:3] = so3.hat(p)
    H[:, 6:9] = -np.eye(3)
    return H


class _Work:
    """The mutable copy of a state one frame works on."""

    def __init__(self, s: StarState) -> None:
        self.R, self.v, self.x = s.R.copy(), s.v.copy(), s.x.copy()
        self.b = np.concatenate([s.b_g, s.b_a])
        self.p, self.P = s.p.copy(), s.P.copy()
        self.C, self.D, self.M = s.C.copy(), s.D.copy(), s.M.copy()

    def state(self, s: StarState) -> StarState:
        return replace(
            s, R=self.R, v=self.v, x=self.x, b_g=self.b[:3].copy(), b_a=self.b[3:].copy(),
            p=self.p, P=self.P, C=self.C, D=self.D, M=self.M,
        )  # fmt: skip

    def flush(self) -> None:
        self.C = np.einsum("ab,nbc->nac", self.M, self.C)
        self.M = np.eye(ROBOT)

    def update(self, i: int, y: Array, sigma: float, bound: float) -> tuple[Array, bool]:
        """One detection ``y`` of landmark ``i``: innovation (before) and whether used."""
        self.flush()
        z = self.R @ y - (self.p[i] - self.x)
        Hr = _robot_rows(self.p[i])
        S_joint = np.zeros((ROBOT + 3, ROBOT + 3))
        cross = self.C[i]
        S_joint[:ROBOT, :ROBOT], S_joint[:ROBOT, ROBOT:] = self.P, cross
        S_joint[ROBOT:, :ROBOT], S_joint[ROBOT:, ROBOT:] = cross.T, self.D[i]
        H = np.hstack([Hr, np.eye(3)])
        S = H @ S_joint @ H.T + sigma**2 * np.eye(3)
        if not float(z @ np.linalg.solve(S, z)) <= bound:
            return z, False
        K = np.linalg.solve(S, H @ S_joint).T  # (18, 3)
        A = np.eye(ROBOT + 3) - K @ H
        Sig = A @ S_joint @ A.T + sigma**2 * (K @ K.T)
        delta = K @ z
        # the other landmarks, conditionally independent of landmark i given the robot:
        # e_j = G_j e_r + w_j, G_j = C_j^T P^-1, w_j unchanged by the detection
        G = np.linalg.solve(self.P, self.C.transpose(1, 0, 2).reshape(ROBOT, -1))
        G = G.reshape(ROBOT, -1, 3).transpose(1, 2, 0)  # (n, 3, 15)
        G[i] = 0.0
        P_new = Sig[:ROBOT, :ROBOT]
        de = G @ delta[:ROBOT]  # (n, 3): the landmarks' errors' shift, G_j delta_r
        W = self.D - G @ self.C  # the w_j's covariances
        C_new = P_new @ G.transpose(0, 2, 1)  # P' G_j^T
        D_new = W + G @ C_new
        dR = delta[0:3]
        Q, J = so3.exp(dR), so3.gamma1(dR)
        de[i] = delta[ROBOT:]
        # retraction X^ <- exp(delta_xi) X^ with delta_xi_p = de + p^ x delta_R
        dp = (self.p @ Q.T + (de + np.cross(self.p, dR)) @ J.T) - self.p
        C_new[i], D_new[i] = Sig[:ROBOT, ROBOT:], Sig[ROBOT:, ROBOT:]
        # e_j = p_j - p^_j changes with p^_j: e_j+ = e_j - dp_j x xi_R
        L = _hats(-dp)  # (n, 3, 3)
        CR = C_new[:, 0:3, :]  # (n, 3, 3) attitude rows of the cross blocks
        D_new = (D_new + L @ CR + CR.transpose(0, 2, 1) @ L.transpose(0, 2, 1)
                 + L @ P_new[0:3, 0:3] @ L.transpose(0, 2, 1))  # fmt: skip
        C_new = C_new + (P_new[:, 0:3] @ L.transpose(0, 2, 1))
        self.R, self.v, self.x = (
            Q @ self.R,
            Q @ self.v + J @ delta[3:6],
            Q @ self.x + J @ delta[6:9],
        )
        self.b = self.b + delta[9:15]
        self.p = self.p + dp
        self.P = _sym(P_new)
        self.C, self.D = C_new, 0.5 * (D_new + D_new.transpose(0, 2, 1))
        return z, True

    def augment(self, ys: Array, sigma: float) -> None:
        """Add landmarks at ``p^ = x^ + R^ y``: ``e_new = F e_r - R^ n``,
        ``F = [-p^ x, 0, I, 0, 0]``; cross block ``P F^T``, own block ``F P F^T + s^2 I``."""
        k = len(ys)
        p_new = self.x + ys @ self.R.T
        C, D = np.zeros((k, ROBOT, 3)), np.zeros((k, 3, 3))
        self.flush()
        for j in range(k):
            F = np.zeros((3, ROBOT))
            F[:, 0:3], F[:, 6:9] = -so3.hat(p_new[j]), np.eye(3)
            C[j] = self.P @ F.T
            D[j] = _sym(F @ self.P @ F.T) + sigma**2 * np.eye(3)
        self.p = np.concatenate([self.p, p_new])
        self.C, self.D = np.concatenate([self.C, C]), np.concatenate([self.D, D])


def correct(
    state: StarState, ids: IdArray, positions: Array, settings: StarSettings
) -> tuple[StarState, InekfCorrection]:
    """One landmark frame (``positions[j]`` of ``ids[j]``, body frame): the known
    landmarks one at a time in the frame's order (gated), then the new ones added.
    ``InekfCorrection.ids``/``innovations``: the known landmarks' innovations, each
    before its own update."""
    ids = np.asarray(ids, dtype=np.int64).reshape(-1)
    m = len(ids)
    require_unique_ids(ids.tolist())
    y = np.asarray(positions, dtype=np.float64).reshape(m, 3)
    known = state.landmark_index()
    old = [j for j in range(m) if int(ids[j]) in known]
    fresh = [j for j in range(m) if int(ids[j]) not in known]
    work = _Work(state)
    bound = math.inf if settings.gate == 1.0 else chi2_3(settings.gate)
    sigma = settings.noise.landmark
    z = np.zeros((len(old), 3))
    for k, j in enumerate(old):
        z[k], _ = work.update(known[int(ids[j])], y[j], sigma, bound)
    if fresh:
        work.augment(y[fresh], sigma)
    out = work.state(state)
    if fresh:
        out = replace(out, ids=np.concatenate([state.ids, ids[fresh]]))
    return out, InekfCorrection(state.stamp_ns, ids[old], z, ids[fresh])
