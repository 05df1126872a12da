"""The development set's targets: issue 16 item 5 (the smoother) and issue 15 item 5 (the
estimate a user gets), each run against the baseline column of the same log and start.

Rows are ``benchmarks/devset.py``'s (``DIR/devset.json``): one dict per (log, start,
estimator) with its scores (``evaluation.scoring.RunScore``'s fields, in SI units) or
``error`` and ``finite`` for a failed run. A check that cannot be judged (no map, no rest,
no blackout, no baseline) is ``None`` and shown as "-".
"""

from __future__ import annotations

import math
from typing import Any

#: The column suffix of a run's smoothed output (``LABEL+smoothed``).
SMOOTHED = "+smoothed"

#: Issue 16 item 5's targets for the smoothed output, against the baseline's column.
ATE_MAX = 0.02  # [m]
MAP_MAX = 0.025  # [m]
TILT_RATIO = 1.2  # of the baseline's tilt
ATE_RATIO = 1.0 / 3.0  # of the baseline's ATE, "where the data allow" (reported, not required)


def _num(r: dict[str, Any], key: str) -> float:
    """A score of run ``r``, NaN when it failed or lacks it."""
    value = r.get(key)
    return float(value) if "error" not in r and value is not None else math.nan


def targets(mine: dict[str, Any], base: dict[str, Any]) -> dict[str, bool | None]:
    """Issue 16 item 5's targets of one smoothed run against the baseline's run of the same
    log and start (``None``: cannot be judged, e.g. no map or a failed baseline)."""

    ate, tilt, map_error = _num(mine, "ate_4dof"), _num(mine, "tilt_deg"), _num(mine, "map_error")
    b_ate, b_tilt = _num(base, "ate_4dof"), _num(base, "tilt_deg")

    def check(value: float, bound: float) -> bool | None:
        if not math.isfinite(bound):
            return None
        return math.isfinite(value) and value <= bound

    if base.get("finite") is False:  # the baseline diverged: any finite estimate is better
        b_ate = math.inf
    return {
        "ate_below_baseline": None if math.isnan(b_ate) else bool(ate < b_ate),
        "ate_third": check(ate, ATE_RATIO * b_ate),
        "ate_2cm": check(ate, ATE_MAX),
        "map_2.5cm": None if not math.isfinite(map_error) else map_error <= MAP_MAX,
        "tilt_1.2x": check(tilt, TILT_RATIO * b_tilt),
    }


def _mark(ok: bool | None) -> str:
    return "-" if ok is None else ("yes" if ok else "**no**")


def targets_table(rows: list[dict[str, Any]], baseline: str) -> str:
    """Per (log, start, smoothed column): ATE / baseline ATE, tilt / baseline tilt, map, and
    which targets are met (ATE below the baseline's, <= 2 cm, map <= 2.5 cm, tilt <= 1.2x;
    and the 1/3 of the baseline's ATE "where the data allow"); worst ATE first. A failed
    (NaN) baseline is beaten by any finite run; its ratios are "-"."""
    index = {(r["case"], r["start"], r["estimator"]): r for r in rows}
    lines = []
    for (case, start, e), r in index.items():
        if not e.endswith(SMOOTHED):
            continue
        base = index.get((case, start, baseline), {"error": "no run", "finite": None})
        ok = targets(r, base)
        met = [ok[k] for k in ("ate_below_baseline", "ate_2cm", "map_2.5cm", "tilt_1.2x")]
        ratio = badness(r) / badness(base) if "error" not in base else math.nan
        # required: none missed, and the absolute ATE bound met (a failed baseline: "-")
        every = all(m is not False for m in met) and ok["ate_2cm"] is not False
        every &= math.isfinite(badness(r)) and badness(r) <= ATE_MAX
        lines.append((ratio, case, start, e, r, base, ok, every))
    head = ["log", "start", "column", "ATE [m]", f"{baseline} ATE", "ratio", "tilt [deg]"]
    head += [f"{baseline} tilt", "map / shape [cm]", "ATE < base", "<= 2 cm", "map <= 2.5 cm"]
    head += ["tilt <= 1.2x", "<= 1/3", "all required"]
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for ratio, case, start, e, r, base, ok, every in sorted(lines, key=lambda x: -badness(x[4])):

        def f(d: dict[str, Any], key: str, fmt: str) -> str:
            return "NaN" if "error" in d else format(float(d[key]), fmt)

        cells = [case, start, e, f(r, "ate_4dof", ".4f"), f(base, "ate_4dof", ".4f")]
        cells += ["-" if math.isnan(ratio) else f"{ratio:.2f}"]
        cells += [f(r, "tilt_deg", ".3f"), f(base, "tilt_deg", ".3f")]
        cells += [map_cell(r)]
        cells += [_mark(ok[k]) for k in ("ate_below_baseline", "ate_2cm", "map_2.5cm")]
        cells += [_mark(ok["tilt_1.2x"]), _mark(ok["ate_third"]), "yes" if every else "**no**"]
        out.append("| " + " | ".join(cells) + " |")
    met = sum(x[-1] for x in lines)
    return "\n".join([*out, "", f"All required targets met on {met}/{len(lines)} runs."])


def extra(r: dict[str, Any], key: str, scale: float) -> str:
    value = r.get(key, math.nan)
    return "-" if value is None or not math.isfinite(value) else f"{value * scale:.1f}"


def map_cell(r: dict[str, Any]) -> str:
    """The map error after the path's alignment / after the map's own [cm]."""
    return f"{extra(r, 'map_error', 100.0)} / {extra(r, 'map_shape', 100.0)}"


def badness(r: dict[str, Any]) -> float:
    return math.inf if "error" in r else float(r["ate_4dof"])


def cell(r: dict[str, Any]) -> str:
    if r.get("missing"):
        return "-"
    if "error" in r:
        return "**NaN**" if r["finite"] is False else "error"
    return f"{r['tilt_deg']:.2f}° / {r['body_velocity']:.3f} / {r['ate_4dof']:.3f}"


#: Issue 15 item 5's targets, against the baseline's run of the same log and start.
ATE_BASE_RATIO = 1.5  # the 4-DoF ATE at most this times the baseline's
REST_MAX = 0.01  # [m/min] position drift over the longest rest
MOVED_MAX = 0.02  # [m] map movement after the blackout
TILT_MAX = 1.0  # [deg] on the fast flight and with the camera-IMU rotation error
ROTATION_ATE_MAX = 0.1  # [m] with the camera-IMU rotation error
#: Issue 15 item 5's checks, in the table's order.
OBSERVER_CHECKS = ("finite", "ate_1.5x", "tilt", "velocity", "rest", "moved", "case")


def observer_targets(
    mine: dict[str, Any], base: dict[str, Any], case: str
) -> dict[str, bool | None]:
    """Issue 15 item 5's targets of one run against the baseline's run of the same log and
    start: finite; ATE <= 1.5x, tilt and body velocity <= the baseline's (a baseline that
    diverged is beaten by any finite run); rest drift < 1 cm/min where the log has a rest;
    map moved < 2 cm where it has a blackout (a smoother writes one map: "-"); tilt < 1°
    on the fast flight, tilt < 1° and ATE < 0.1 m with the camera-IMU rotation error
    (``case``: ``fast-flight*``, ``*rotation*``)."""
    finite = bool(mine.get("finite")) and "error" not in mine
    diverged = base.get("finite") is False

    def against(key: str, ratio: float) -> bool | None:
        if not finite:
            return False
        if diverged:
            return True
        bound = ratio * _num(base, key)
        return None if math.isnan(bound) else _num(mine, key) <= bound

    def below(key: str, bound: float) -> bool | None:
        value = _num(mine, key)
        return (False if not finite else None) if math.isnan(value) else value < bound

    tilt, ate = _num(mine, "tilt_deg"), _num(mine, "ate_4dof")
    special: bool | None = None
    if case.startswith("fast-flight"):
        special = finite and tilt < TILT_MAX
    elif "rotation" in case:
        special = finite and tilt < TILT_MAX and ate < ROTATION_ATE_MAX
    return {
        "finite": finite,
        "ate_1.5x": against("ate_4dof", ATE_BASE_RATIO),
        "tilt": against("tilt_deg", 1.0),
        "velocity": against("body_velocity", 1.0),
        "rest": below("rest_drift", REST_MAX),
        "moved": below("map_movement", MOVED_MAX),
        "case": special,
    }


def observer_targets_table(rows: list[dict[str, Any]], baseline: str) -> str:
    """Issue 15 item 5's targets for every column but the baseline, a row per (log, start,
    column), worst ATE ratio to the baseline first; then per column the runs meeting every
    target that applies."""
    index = {(r["case"], r["start"], r["estimator"]): r for r in rows}
    lines = []
    for (case, start, e), r in index.items():
        if e == baseline:
            continue
        base = index.get((case, start, baseline), {"error": "no run", "finite": None})
        ok = observer_targets(r, base, case)
        ratio = badness(r) / badness(base) if "error" not in base else math.nan
        every = all(ok[k] is not False for k in OBSERVER_CHECKS)
        lines.append((ratio, case, start, e, r, base, ok, every))
    head = ["log", "start", "column", "tilt / vel / ATE", f"{baseline}: tilt / vel / ATE"]
    head += ["ATE ratio", "rest [cm/min]", "map moved [cm]", "finite", "ATE <= 1.5x"]
    head += ["tilt <=", "vel <=", "rest < 1", "moved < 2", "fast / rotation", "all"]
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]

    def worst(x: tuple[Any, ...]) -> float:  # failed runs, then no ratio, then the ratio
        if not math.isfinite(badness(x[4])):
            return -math.inf
        return -math.inf if math.isnan(x[0]) else -float(x[0])

    for ratio, case, start, e, r, base, ok, every in sorted(lines, key=worst):
        cells = [case, start, e, cell(r), cell(base)]
        cells += ["-" if not math.isfinite(ratio) else f"{ratio:.2f}"]
        cells += [extra(r, "rest_drift", 100.0), extra(r, "map_movement", 100.0)]
        cells += [_mark(ok[k]) for k in OBSERVER_CHECKS] + ["yes" if every else "**no**"]
        out.append("| " + " | ".join(cells) + " |")
    counts: dict[str, tuple[int, int]] = {}
    for *_, e, _r, _b, _ok, every in lines:
        met, n = counts.get(e, (0, 0))
        counts[e] = (met + every, n + 1)
    summary = "; ".join(f"{e} {met}/{n}" for e, (met, n) in counts.items())
    return "\n".join([*out, "", f"Every target met: {summary} runs."])
