"""Is a smoothed error the data's, or the start's? The smoother started from the truth.

    python benchmarks/smoother_truth.py --out DIR [--realdata DIR] [--cases NAME,...]
        [--case-seed N] [--holdout] [--duration S] [--config LABEL=CONFIG.yaml]... [--after 10]

For each development-set log (``benchmarks/devset.py``'s cases and cache, ``DIR/logs``),
``lislam run`` with the defaults from the identity start (``observer``: the smoother
started from the observer, as a user gets it), then the same run with the smoother's start
replaced by the truth (``truth``: the true attitude, velocity and position at every IMU
stamp, the true map and the IMU's true initial biases — the simulator's, or EuRoC's own
estimate averaged — in place of the observer's estimate; the observer's run and everything
else unchanged). Each ``--config`` adds a pair of columns with that configuration (e.g. the
simulator's own noise model for the smoother).

If both starts reach the same cost and the same errors, the smoother's error is that of the
model's least-squares (MAP) estimate on these data: no better start changes it, only more
information or a truer model does. Scores as ``devset.py`` (after ``--after`` s: tilt
[deg] / body velocity [m/s] / 4-DoF ATE [m], the map after the path's alignment and its
shape [cm]); the final cost is the smoother's (half chi-square, its last solve). On a log
with a blackout, the position error outside it (more than 5 s after) and inside it, with
the 4-DoF alignment fitted on the outside span.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from numpy.typing import NDArray

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from devset import Case, Simulation, _sources_hash, build, cases, score_one
from devtargets import cell, map_cell

from lislam_cli.config.runconfig import config_from_dict
from lislam_cli.core import so3
from lislam_cli.evaluation.alignment import align_4dof
from lislam_cli.evaluation.output import RunData, read_run
from lislam_cli.run import pipeline
from lislam_cli.sim.devset import DevSimulation
from lislam_cli.smoother.problem import SmootherInput
from lislam_cli.smoother.solve import SmoothResult

Array = NDArray[np.float64]


def truth_states(sim: Simulation, stamps: NDArray[np.int64]) -> tuple[Array, Array, Array]:
    """The true IMU attitude, velocity and position at ``stamps`` (ns)."""
    if isinstance(sim, DevSimulation):
        t = sim.truth(stamps)
        return t.R, t.v, t.x
    s = sim.gt_stamps
    j = np.clip(np.searchsorted(s, stamps, side="right") - 1, 0, len(s) - 2)
    alpha = ((stamps - s[j]) / (s[j + 1] - s[j]))[:, None]
    R0, R1 = sim.gt_rotations[j], sim.gt_rotations[j + 1]
    rel = np.array([so3.log(a.T @ b) for a, b in zip(R0, R1, strict=True)])
    R = np.einsum("nij,njk->nik", R0, so3.exp_many(alpha * rel))
    x = (1.0 - alpha) * sim.gt_positions[j] + alpha * sim.gt_positions[j + 1]
    v = (1.0 - alpha) * sim.gt_velocities[j] + alpha * sim.gt_velocities[j + 1]
    return R, v, x


def truth_biases(sim: Simulation) -> tuple[Array, Array]:
    """The IMU's true biases at the start (the simulator's), or EuRoC's estimate's mean."""
    if isinstance(sim, DevSimulation):
        imu = sim.scenario.imu
        return np.asarray(imu.gyro_bias, float), np.asarray(imu.accel_bias, float)
    return sim.gt_gyro_bias.mean(axis=0), sim.gt_accel_bias.mean(axis=0)


def from_truth(data: SmootherInput, sim: Simulation) -> SmootherInput:
    """``data`` with the observer's estimate replaced by the truth (module docstring)."""
    R, v, x = truth_states(sim, data.imu_stamps)
    true = dict(zip(sim.true_map.ids.tolist(), sim.true_map.positions, strict=True))
    p = np.array([true.get(int(i), q) for i, q in zip(data.map_ids, data.map_p, strict=True)])
    bg, ba = truth_biases(sim)
    return replace(data, est_R=R, est_v=v, est_x=x, map_p=p.reshape(-1, 3), gyro_bias=bg,
                   accel_bias=ba)  # fmt: skip


@contextmanager
def smoother_from_truth(sim: Simulation) -> Iterator[None]:
    """``lislam run``'s smoother started from the truth while inside."""
    original: Callable[..., SmoothResult] = pipeline.smooth

    def smooth(data: SmootherInput, settings: Any) -> SmoothResult:
        return original(from_truth(data, sim), settings)

    pipeline.smooth = smooth
    try:
        yield
    finally:
        pipeline.smooth = original


def final_cost(run: RunData) -> float:
    """The smoother's final cost from the output's metadata (NaN: it did not run)."""
    return run.info.smoother.final_cost if run.info.smoother is not None else math.nan


def gap_errors(run: RunData, gap: tuple[float, float], after: float) -> tuple[float, float]:
    """The smoothed position error [m rms] outside a blackout ``gap`` [s after the first
    estimate] (from ``after`` on, more than 5 s after the gap) and inside it, with one 4-DoF
    alignment on the outside span, at the truth's stamps."""
    if run.truth is None or run.smoothed is None:
        return math.nan, math.nan
    ok, est = run.smoothed.interpolate(run.truth.stamps_ns, int(0.1e9))
    t = (run.truth.stamps_ns[ok] - run.start_ns) * 1e-9
    truth = run.truth.x[ok]
    inside = (t >= gap[0]) & (t <= gap[1])
    outside = (t >= after) & ~((t >= gap[0]) & (t <= gap[1] + 5.0))
    fit = align_4dof(est.x[outside], truth[outside], run.info.gravity)
    err = np.linalg.norm(fit.points(est.x) - truth, axis=1)
    return float(np.sqrt(np.mean(err[outside] ** 2))), float(np.sqrt(np.mean(err[inside] ** 2)))


def run(log: Path, out: Path, config: dict[str, Any], case: Case, after: float) -> dict[str, Any]:
    """One run, its smoothed scores, the smoother's final cost and, with a blackout, the
    errors outside and inside it."""
    pipeline.run_log(log, out, config_from_dict(config), force=True)
    scores = score_one(out, case, after, 0.0)
    data = read_run(out)
    row = {**scores.get("+smoothed", scores[""]), "cost": final_cost(data)}
    if case.blackout is not None:
        row["outside_gap"], row["in_gap"] = gap_errors(data, case.blackout, after)
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--out", type=Path, required=True, help="devset.py's cache folder")
    ap.add_argument("--realdata", type=Path, default=ROOT.parent / "shared" / "realdata")
    ap.add_argument("--cases", help="only these cases (comma-separated names)")
    ap.add_argument("--case-seed", type=int, default=0)
    ap.add_argument("--holdout", action="store_true", help="also the cases kept aside")
    ap.add_argument("--config", action="append", default=[], help="LABEL=CONFIG.yaml")
    ap.add_argument("--after", type=float, default=10.0)
    ap.add_argument("--duration", type=float, help="shorten the simulated cases [s]")
    args = ap.parse_args()
    configs: dict[str, dict[str, Any]] = {"default": {}}
    for text in args.config:
        label, _, path = text.partition("=")
        configs[label] = dict(yaml.safe_load(Path(path).read_text()) or {})
    chosen = set(args.cases.split(",")) if args.cases else None
    todo = [
        c for c in cases(args.realdata, args.holdout, args.duration, args.case_seed)
        if chosen is None or c.name in chosen
    ]  # fmt: skip
    sources = _sources_hash()
    runs = args.out / "truth-runs"
    runs.mkdir(parents=True, exist_ok=True)
    results: list[dict[str, Any]] = []
    for case in todo:
        log, _ = build(case, args.out / "logs", sources)
        sim = case.build()
        for label, config in configs.items():
            for start in ("observer", "truth"):
                out = runs / f"{case.name}.{label}.{start}.lislam.mcap"
                if start == "truth":
                    with smoother_from_truth(sim):
                        r = run(log, out, config, case, args.after)
                else:
                    r = run(log, out, config, case, args.after)
                results.append({"case": case.name, "config": label, "start": start, **r})
                gap = f", outside / in the gap {r['outside_gap']:.4f} / {r['in_gap']:.4f} m" if (
                    "in_gap" in r) else ""  # fmt: skip
                print(f"{case.name} {label} {start}: {cell(r)} map {map_cell(r)} "
                      f"cost {r['cost']:.6g}{gap}", flush=True)  # fmt: skip
        (args.out / "smoother_truth.json").write_text(json.dumps(results, indent=1))
    print()
    head = ["log"]
    for label in configs:
        for start in ("observer", "truth"):
            head += [f"{label}, from the {start}: tilt / vel / ATE", "map / shape [cm]", "cost"]
    print("| " + " | ".join(head) + " |\n|" + "---|" * len(head))
    for case in todo:
        cells = [case.name]
        for label in configs:
            for start in ("observer", "truth"):
                r = next(x for x in results if (x["case"], x["config"], x["start"]) == (
                    case.name, label, start))  # fmt: skip
                cells += [cell(r), map_cell(r), f"{r['cost']:.6g}"]
        print("| " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
