"""The camera-IMU translation correction: found from the solved cost at several values
(``docs/smoother.md``, "Calibration").

GTSAM has no range factor whose sensor offset is a variable, so in a solve the
translation ``t`` is held (the projection and the range factors both use it: the model is
consistent) and the profile cost ``P(t)`` (the solved cost at ``t``, plus the prior
``|t|^2 / (2 translation_prior^2)``) is minimised over ``t``: solves at ``t0`` and
``t0 +- h e_i`` and ``t0 + h (e_i + e_j)`` give ``P``'s quadratic exactly (ten solves), the
next ``t0`` is its vertex; repeated while the vertex moves more than ``h``, up to
``translation_solves``. The cost is half the chi-square, so the covariance is the inverse
of ``P``'s Hessian (its negative curvatures, noise in a direction the data cannot see,
taken as zero: there the prior decides).
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import replace

import numpy as np
from numpy.typing import NDArray

from lislam_cli.config.smoother import SmootherSettings
from lislam_cli.smoother.lm import Failure, State

__all__ = ["PROBE_M", "profile"]

Array = NDArray[np.float64]

PROBE_M = 0.01  # [m] the step of the probing solves (inside the robust kernel's width)


def _at(state: State, t: Array) -> State:
    return State(replace(state.start, translation=np.asarray(t, dtype=np.float64)))


def profile(
    settings: SmootherSettings, state: State, solve_at: Callable[[State], State | Failure]
) -> tuple[State, Array] | Failure:
    """The solve at the profile's minimum (from the solved ``state``, its ``t`` the first
    centre) and the translation's standard deviations [m] (IMU axes); ``solve_at``: one
    solve from a start."""
    h = PROBE_M
    prior = 1.0 / settings.translation_prior**2
    centre = state
    solves = state.solves
    sigma = np.full(3, np.nan)
    while True:
        t0 = centre.start.translation
        assert t0 is not None
        cost: dict[tuple[int, ...], float] = {(): centre.cost}
        probes: list[tuple[int, ...]] = [(i,) for i in range(3)]
        probes += [(-1 - i,) for i in range(3)]
        probes += list(itertools.combinations(range(3), 2))
        for p in probes:
            d = np.zeros(3)
            for i in p:
                d[i if i >= 0 else -1 - i] += h if i >= 0 else -h
            s = solve_at(_at(centre, t0 + d))
            if isinstance(s, Failure):
                return s
            solves += s.solves
            cost[p] = s.cost
        g, H = np.zeros(3), np.zeros((3, 3))
        for i in range(3):
            up, down = cost[(i,)], cost[(-1 - i,)]
            g[i] = (up - down) / (2 * h)
            H[i, i] = (up + down - 2 * cost[()]) / h**2
        for i, j in itertools.combinations(range(3), 2):
            H[i, j] = H[j, i] = (cost[(i, j)] - cost[(i,)] - cost[(j,)] + cost[()]) / h**2
        w, U = np.linalg.eigh(H)  # a direction the data cannot see: the prior's alone
        H = (U * np.maximum(w, 0.0)) @ U.T + prior * np.eye(3)
        g += prior * t0
        step = -np.linalg.solve(H, g)
        sigma = np.sqrt(np.diag(np.linalg.inv(H)))
        nxt = solve_at(_at(centre, t0 + step))
        if isinstance(nxt, Failure):
            return nxt
        solves += nxt.solves
        centre = nxt
        if float(np.linalg.norm(step)) <= h or solves + 11 > settings.translation_solves:
            break
    return replace(centre, solves=solves), sigma
