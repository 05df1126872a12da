"""Issue 15's development set: build every log, run every estimator, print one table.

    python benchmarks/devset.py --out DIR [--realdata DIR] [--estimator LABEL=CONFIG.yaml]...
        [--holdout] [--cases NAME,...] [--duration S] [--after 10]
        [--starts identity,truth,random] [--random-starts K] [--seed S]
        [--baseline inekf] [--rescore] [--from-json]

Logs (``sim.devset`` and ``sim.euroc``; ``lislam simulate CASE`` writes the same files):
the simulated fast flight, car, blackout, long rest and 5-degree camera-IMU rotation, and
from ``--realdata`` (``../shared/realdata``; skipped when absent) EuRoC V1_02 (also with a
5-degree rotation and with a 10 s blackout) and the four BROAD trials, written as ROS 1
bags with ``fiducial_msgs`` detections (``../shared/peers.md``). Each log is cached in
``DIR/logs`` under the SHA-256 of its definition, its input files and the simulator's and
writers' sources: a second run builds nothing. ``--holdout`` adds the cases kept aside
(another fast flight, a slow indoor walk and, with ``--realdata``, every real recording
again with another landmark layout: seed 11, 25 landmarks instead of 40), reported in their
own table.

Estimators are columns, each a run configuration (``lislam run --config``): by default the
observer (the defaults) and, when this lislam accepts ``estimator: inekf``, the invariant
EKF, each with ``smoother: false`` (the scores are of ``/lislam/pose``);
``--estimator LABEL=FILE`` (repeatable; ``LABEL=`` for the defaults) replaces them. Every
(log, start, estimator) is run by ``lislam run``'s ``run_log`` from the identity start (the
configuration's ``initial``) and from the truth start (``initial`` set to the true pose
and velocity at the first IMU sample) and, with ``--starts ...,random``, from
``--random-starts`` K attitudes drawn with ``--seed`` (``random0`` tilted 179 degrees from
the true attitude about a random horizontal axis, the others uniformly random rotations;
zero velocity and position, as the identity start; each row has its angle and its tilt
from the truth), and scored by
``evaluation.scoring.score_run`` from ``--after`` seconds on: tilt [deg] / body velocity
[m/s] / 4-DoF ATE [m], the position drift over the longest rest [cm/min], the map movement
after the blackout [cm], the final map's error after the same alignment [cm], and whether
the estimate stayed finite. A run with the smoother's output (``/lislam/smoothed/*``) is
also scored on it, as the column ``LABEL+smoothed``; then a second table checks issue 16
item 5's targets for each smoothed column against the ``--baseline`` column (``inekf``)
of the same log and start: ATE below the baseline's, <= 2 cm, map <= 2.5 cm, tilt <= 1.2x
the baseline's (and, reported, ATE <= 1/3 of the baseline's), and a third issue 15
item 5's for every other column, smoothed or not (``devtargets.py``). Rows are sorted worst
first by the first estimator's ATE (a non-finite run first). Every number is measured in
this run; ``DIR/devset.json`` holds them all (``--from-json`` prints its tables again;
``--rescore`` scores the outputs already in ``DIR/runs`` without running anything).
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import math
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from mcap.reader import make_reader
from numpy.typing import NDArray

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))  # devtargets, also when loaded by path (tests)

from devtargets import (
    SMOOTHED,
    badness,
    cell,
    extra,
    map_cell,
    observer_targets_table,
    targets_table,
)

from lislam_cli.config.runconfig import config_from_dict
from lislam_cli.core import so3
from lislam_cli.errors import ConfigError, LislamError
from lislam_cli.evaluation.scoring import score_outputs
from lislam_cli.observer.blocks import compile_core
from lislam_cli.run.pipeline import run_log
from lislam_cli.sim.devset import (
    CASES,
    HOLDOUT_CASES,
    ROTATION_ERROR_AXIS,
    DevSimulation,
    dev_case,
    simulate_dev,
)
from lislam_cli.sim.euroc import EurocScenario, EurocSimulation, load_euroc
from lislam_cli.sim.write import default_log_name, write_simulation

Simulation = DevSimulation | EurocSimulation

#: Sources whose change changes a written log (the cache key includes their bytes).
SOURCES = ("lislam_cli/sim", "lislam_cli/logs", "lislam_cli/msgs", "lislam_cli/core")


@dataclass(frozen=True)
class Case:
    """One log of the development set: how to build it and what is special about it."""

    name: str
    build: Callable[[], Simulation]
    spec: str  # the definition, hashed into the cache key
    inputs: tuple[Path, ...] = ()
    fmt: str = "mcap"
    detections: str = "lislam"
    blackout: tuple[float, float] | None = None  # [s after the first IMU sample]
    holdout: bool = False


def _sim_case(name: str, duration: float | None, holdout: bool = False, seed: int = 0) -> Case:
    sc = dev_case(name, seed, duration)
    blackout = sc.blackouts[0] if sc.blackouts else None
    label = _seeded(name, seed)
    return Case(label, lambda: simulate_dev(sc), repr(sc), blackout=blackout, holdout=holdout)


def _seeded(name: str, seed: int) -> str:
    """A case's name with another seed than the development set's (``-sN``)."""
    return name if seed == 0 else f"{name}-s{seed}"


def _euroc_case(name: str, folder: Path, camera: Path, **changes: Any) -> Case:
    sc = EurocScenario(folder / "imu0.csv", folder / "groundtruth.csv", camera, **changes)
    blackout = sc.blackouts[0] if sc.blackouts else None
    inputs = (sc.imu, sc.groundtruth, camera)
    spec = repr(dataclasses.replace(sc, imu=Path(), groundtruth=Path(), camera=None))
    return Case(name, lambda: load_euroc(sc), spec, inputs, "ros1", "fiducial", blackout)


def _rotation_5deg() -> tuple[float, float, float]:
    """The rotation-error case's rotation vector: 5 degrees about ``ROTATION_ERROR_AXIS``."""
    axis = np.asarray(ROTATION_ERROR_AXIS) / np.linalg.norm(ROTATION_ERROR_AXIS)
    x, y, z = (float(c) for c in math.radians(5.0) * axis)
    return x, y, z


def cases(
    realdata: Path | None, holdout: bool, duration: float | None, seed: int = 0
) -> list[Case]:
    """The development set (``holdout``: with the cases kept aside).

    ``seed`` draws every simulated case's noise, biases and landmarks, and every real
    recording's landmark layout and detection noise, anew (names end in ``-sN``): the
    same kinds of log, none of them the ones the defaults were developed on.
    """
    out = [_sim_case(name, duration, seed=seed) for name in CASES]
    if realdata is not None:
        v102 = realdata / "euroc_v1_02_medium"
        cam = v102 / "cam0_sensor.yaml"
        rot5 = _rotation_5deg()
        out += [
            _euroc_case(_seeded("euroc-v102", seed), v102, cam, seed=seed),
            _euroc_case(
                _seeded("euroc-v102-rotation-5deg", seed), v102, cam, rotation_error=rot5, seed=seed
            ),
            _euroc_case(
                _seeded("euroc-v102-blackout", seed),
                v102,
                cam,
                blackouts=((15.0, 25.0),),
                seed=seed,
            ),
        ]
        broad = realdata / "broad"
        for trial in ("03", "05", "09", "15"):
            folder = broad / f"broad_{trial}"
            if (folder / "imu0.csv").is_file():
                name = _seeded(f"broad-{trial}", seed)
                out.append(_euroc_case(name, folder, broad / "cam0_sensor.yaml", seed=seed))
    if holdout:
        out += [_sim_case(name, duration, holdout=True, seed=seed) for name in HOLDOUT_CASES]
        out += [_layout(c, seed) for c in out if c.inputs and not c.holdout and c.blackout is None]
    return out


#: The held-out layout of a real recording: another seed, fewer landmarks.
HOLDOUT_LAYOUT = {"seed": 11, "n_landmarks": 25}


def _layout(case: Case, seed: int = 0) -> Case:
    """``case`` (a real recording) with the held-out landmark layout (seeded ``seed``)."""
    folder, camera = case.inputs[0].parent, case.inputs[2]
    layout = {**HOLDOUT_LAYOUT, "seed": HOLDOUT_LAYOUT["seed"] + seed}
    name = f"{case.name}-layout{layout['seed']}"
    rot = _rotation_5deg() if "rotation-5deg" in case.name else (0.0, 0.0, 0.0)
    out = _euroc_case(name, folder, camera, rotation_error=rot, **layout)
    return dataclasses.replace(out, holdout=True)


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _sources_hash() -> str:
    h = hashlib.sha256()
    for folder in SOURCES:
        for f in sorted((ROOT / folder).rglob("*.py")):
            h.update(f.relative_to(ROOT).as_posix().encode())
            h.update(f.read_bytes())
    return h.hexdigest()


def _truth_start(sim: Simulation) -> dict[str, Any]:
    """The configuration's ``initial`` at the truth: pose and velocity at the first IMU sample."""
    if isinstance(sim, DevSimulation):
        truth = sim.truth(sim.imu_stamps[:1])
        R, v, x = truth.R[0], truth.v[0], truth.x[0]
    else:
        stamp = int(sim.imu_stamps[0])
        R, x = sim.pose_at(stamp)
        v = np.array([np.interp(stamp, sim.gt_stamps, sim.gt_velocities[:, k]) for k in range(3)])
    return {
        "attitude": {"quaternion_xyzw": [float(c) for c in so3.to_quaternion_xyzw(R)]},
        "velocity": [float(c) for c in v],
        "position": [float(c) for c in x],
    }


#: ``random0``'s tilt from the true attitude [deg]: nearly upside down.
FLIPPED_DEG = 179.0


def _uniform_rotation(rng: np.random.Generator) -> NDArray[np.float64]:
    """A rotation drawn uniformly (Haar measure): a normalised 4-D Gaussian quaternion."""
    q = rng.standard_normal(4)
    return so3.from_quaternion_xyzw(q / np.linalg.norm(q))


@dataclass(frozen=True)
class AttitudeStart:
    """One drawn start: its name, attitude (body to world) and its distance from the truth."""

    name: str
    R: NDArray[np.float64]
    angle_deg: float  # the rotation angle between it and the true attitude
    tilt_deg: float  # the angle between its and the true gravity direction in the body


def attitude_starts(truth_R: NDArray[np.float64], k: int, seed: int) -> list[AttitudeStart]:
    """``k`` start attitudes (``random0`` .. ``random{k-1}``) drawn with ``seed``: the first
    the truth turned ``FLIPPED_DEG`` about a random horizontal (world) axis, the others
    uniformly random rotations (independent of the truth)."""
    if k < 1:
        raise ValueError(f"--random-starts must be >= 1, got {k}")
    rng = np.random.default_rng(seed)
    heading = rng.uniform(0.0, 2.0 * math.pi)
    axis = np.array([math.cos(heading), math.sin(heading), 0.0])
    drawn = [so3.exp(math.radians(FLIPPED_DEG) * axis) @ truth_R]
    drawn += [_uniform_rotation(rng) for _ in range(k - 1)]
    up = np.array([0.0, 0.0, 1.0])
    out = []
    for i, R in enumerate(drawn):
        angle = float(np.linalg.norm(so3.log(truth_R.T @ R)))
        a, b = truth_R.T @ up, R.T @ up
        tilt = math.atan2(float(np.linalg.norm(np.cross(a, b))), float(a @ b))
        out.append(AttitudeStart(f"random{i}", R, math.degrees(angle), math.degrees(tilt)))
    return out


def starts(
    kinds: list[str], truth_start: dict[str, Any], k: int, seed: int
) -> list[tuple[str, dict[str, Any], dict[str, float]]]:
    """Each start of ``kinds`` (``identity``, ``truth``, ``random``): its name, what it puts
    in the configuration's ``initial`` and, for a drawn one, its angle and tilt from the truth."""
    out: list[tuple[str, dict[str, Any], dict[str, float]]] = []
    for kind in kinds:
        if kind == "identity":
            out.append((kind, {}, {}))
        elif kind == "truth":
            out.append((kind, dict(truth_start), {}))
        elif kind == "random":
            q = truth_start["attitude"]["quaternion_xyzw"]
            truth_R = so3.from_quaternion_xyzw(np.asarray(q, dtype=np.float64))
            for a in attitude_starts(truth_R, k, seed):
                quat = [float(c) for c in so3.to_quaternion_xyzw(a.R)]
                initial = {"attitude": {"quaternion_xyzw": quat}}
                out.append((a.name, initial, {"start_angle_deg": a.angle_deg,
                                              "start_tilt_deg": a.tilt_deg}))  # fmt: skip
        else:
            raise ValueError(f"unknown start {kind!r} (identity, truth, random)")
    return out


def build(case: Case, folder: Path, sources: str) -> tuple[Path, dict[str, Any]]:
    """The case's log in ``folder`` (built unless cached) and its sidecar facts."""
    key = hashlib.sha256(
        json.dumps(
            {
                "spec": case.spec,
                "inputs": [_sha256(p) for p in case.inputs],
                "fmt": case.fmt,
                "detections": case.detections,
                "sources": sources,
            },
            sort_keys=True,
        ).encode()
    ).hexdigest()[:16]
    log = folder / default_log_name(f"{case.name}-{key}", case.fmt)
    side = folder / f"{case.name}-{key}.json"
    if log.exists() and side.is_file():
        return log, json.loads(side.read_text())
    folder.mkdir(parents=True, exist_ok=True)
    tic = time.perf_counter()
    sim = case.build()
    write_simulation(sim, log, force=True, fmt=case.fmt, detections=case.detections)
    facts = {"truth_start": _truth_start(sim), "built_seconds": time.perf_counter() - tic}
    side.write_text(json.dumps(facts, indent=1, sort_keys=True))
    return log, facts


def default_estimators() -> dict[str, dict[str, Any]]:
    """The observer, and the invariant EKF when this lislam has it (``estimator: inekf``);
    each alone (``smoother: false`` where lislam has the smoother: its output is not scored)."""
    alone: dict[str, Any] = {}
    try:
        config_from_dict({"smoother": False})
    except ConfigError:
        pass
    else:
        alone = {"smoother": False}
    out: dict[str, dict[str, Any]] = {"observer": dict(alone)}
    try:
        config_from_dict({"estimator": "inekf"})
    except ConfigError:
        print("note: this lislam has no 'estimator: inekf'; observer column only", file=sys.stderr)
    else:
        out["inekf"] = {"estimator": "inekf", **alone}
    return out


def _estimator_arg(text: str) -> tuple[str, dict[str, Any]]:
    label, _, path = text.partition("=")
    if not label:
        raise SystemExit(f"--estimator needs LABEL=CONFIG.yaml, got {text!r}")
    data = yaml.safe_load(Path(path).read_text()) if path else {}
    return label, dict(data or {})


def _failed(err: LislamError, seconds: float) -> dict[str, Any]:
    message = str(err)
    finite = "no longer finite" not in message
    return {"error": message, "finite": False if not finite else None, "seconds": seconds}


def smoother_status(out: Path) -> dict[str, Any]:
    """Whether the run's smoother converged and why not (its ``lislam`` metadata; empty when
    the run did not smooth)."""
    with out.open("rb") as f:
        meta: dict[str, str] = {}
        for record in make_reader(f).iter_metadata():
            meta.update(record.metadata)
    if "smoother_converged" not in meta:
        return {}
    return {
        "smoother_converged": meta["smoother_converged"] == "true",
        "smoother_reason": meta.get("smoother_reason", ""),
    }


def score_one(out: Path, case: Case, after: float, seconds: float) -> dict[str, dict[str, Any]]:
    """Scores of a run's output: ``""`` its estimate's, ``"+smoothed"`` its smoother's (each
    with the smoother's status, when it ran)."""
    try:
        scores = score_outputs(out, after, case.blackout)
    except LislamError as err:
        return {"": _failed(err, seconds)}
    names = {"estimate": "", "smoothed": SMOOTHED}
    status = smoother_status(out)
    return {
        names[k]: {**dataclasses.asdict(v), "seconds": seconds, **status} for k, v in scores.items()
    }


def run_one(
    log: Path, out: Path, config: dict[str, Any], case: Case, after: float
) -> dict[str, dict[str, Any]]:
    """Run and score one (log, configuration); a failed run is recorded, not raised."""
    tic = time.perf_counter()
    try:
        run_log(log, out, config_from_dict(config), force=True)
    except LislamError as err:
        return {"": _failed(err, time.perf_counter() - tic)}
    return score_one(out, case, after, time.perf_counter() - tic)


def table(rows: list[dict[str, Any]], estimators: list[str]) -> str:
    """One markdown table: a row per (log, start), worst first by the first estimator.

    Per estimator: tilt [deg] / body velocity [m/s] / 4-DoF ATE [m] (or NaN), the rest
    drift [cm/min], the map movement after the blackout [cm] ("-": no rest, no blackout)
    and whether the estimate stayed finite; then a line of never-NaN flags.
    """
    head = ["log", "start"]
    for e in estimators:
        head += [f"{e}: tilt / vel / ATE", "map / shape [cm]", "rest [cm/min]", "map moved [cm]"]
        head += ["finite"]
    missing: dict[str, Any] = {"error": "no such output", "finite": None, "missing": True}

    def row(case: str, start: str, e: str) -> dict[str, Any]:
        key = (case, start, e)
        return next((r for r in rows if (r["case"], r["start"], r["estimator"]) == key), missing)

    keys = sorted(
        {(r["case"], r["start"]) for r in rows}, key=lambda k: -badness(row(*k, estimators[0]))
    )
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for case, start in keys:
        cells = [case, start]
        for e in estimators:
            r = row(case, start, e)
            if r.get("missing"):
                cells += ["-"] * 5
                continue
            cells += [
                cell(r),
                map_cell(r),
                extra(r, "rest_drift", 100.0),
                extra(r, "map_movement", 100.0),
                "yes" if r.get("finite") else "**no**",
            ]
        out.append("| " + " | ".join(cells) + " |")
    flags = []
    for e in estimators:
        mine = [r for r in rows if r["estimator"] == e]
        good = sum(bool(r.get("finite")) for r in mine)
        verdict = "never NaN" if good == len(mine) else "NaN or failed"
        flags.append(f"{e} {verdict} ({good}/{len(mine)} runs finite)")
    return "\n".join([*out, "", "; ".join(flags) + "."])


def starts_table(rows: list[dict[str, Any]], estimators: list[str]) -> str:
    """The drawn starts (``random``): per (log, start) its angle and tilt from the truth and
    each column's tilt / body velocity / ATE and map error; "-": no such output (a smoother
    that did not converge writes none). Empty when no start was drawn."""
    drawn = [r for r in rows if "start_angle_deg" in r]
    if not drawn:
        return ""
    head = ["log", "start", "angle from truth [deg]", "tilt from truth [deg]"]
    for e in estimators:
        head += [f"{e}: tilt / vel / ATE", "map / shape [cm]"]
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    keys = dict.fromkeys((r["case"], r["start"]) for r in drawn)
    for case, start in keys:
        mine = {r["estimator"]: r for r in rows if (r["case"], r["start"]) == (case, start)}
        first = next(iter(mine.values()))
        cells = [case, start, f"{first['start_angle_deg']:.1f}", f"{first['start_tilt_deg']:.1f}"]
        for e in estimators:
            r = mine.get(e)
            if r is not None:
                cells += [cell(r), map_cell(r)]
                continue
            base = mine.get(e.removesuffix(SMOOTHED), {})
            if e.endswith(SMOOTHED) and base.get("smoother_converged") is False:
                cells += [f"**not converged** ({base.get('smoother_reason', '')})", "-"]
            else:
                cells += ["-", "-"]
        out.append("| " + " | ".join(cells) + " |")
    return "\n".join(out)


def print_tables(rows: list[dict[str, Any]], estimators: list[str], baseline: str) -> None:
    """The development set's table (and its targets when a baseline column is there), then
    the held-out cases' own."""
    for title, mine in (("", [r for r in rows if not r["holdout"]]), ("Held-out cases", [
        r for r in rows if r["holdout"]
    ])):  # fmt: skip
        if not mine:
            continue
        if title:
            print(f"\n{title}:\n")
        print(table(mine, estimators))
        if baseline in estimators and any(e.endswith(SMOOTHED) for e in estimators):
            print(f"\nTargets (issue 16 item 5) against {baseline}:\n")
            print(targets_table(mine, baseline))
        if baseline in estimators and len(estimators) > 1:
            print(f"\nTargets (issue 15 item 5) against {baseline}:\n")
            print(observer_targets_table(mine, baseline))
        drawn = starts_table(mine, estimators)
        if drawn:
            print(f"\nDrawn start attitudes:\n\n{drawn}")


def main() -> None:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--out", type=Path, required=True, help="cache of logs, runs and results")
    ap.add_argument("--realdata", type=Path, default=ROOT.parent / "shared" / "realdata")
    ap.add_argument("--estimator", action="append", default=[], help="LABEL=CONFIG.yaml")
    ap.add_argument("--holdout", action="store_true", help="also the cases kept aside")
    ap.add_argument("--cases", help="only these cases (comma-separated names)")
    ap.add_argument("--duration", type=float, help="shorten the simulated cases [s]")
    ap.add_argument("--after", type=float, default=10.0, help="scores from this time on [s]")
    ap.add_argument("--from-json", action="store_true", help="print DIR/devset.json's tables")
    ap.add_argument("--starts", default="identity,truth", help="identity, truth, random")
    ap.add_argument("--random-starts", type=int, default=3, help="K drawn attitudes (random)")
    ap.add_argument("--seed", type=int, default=0, help="the drawn attitudes' seed (random)")
    ap.add_argument("--case-seed", type=int, default=0, help="other noise and layouts (-sN)")
    ap.add_argument("--baseline", default="inekf", help="the column the targets compare with")
    ap.add_argument("--rescore", action="store_true", help="score DIR/runs' outputs, run none")
    args = ap.parse_args()
    if args.from_json:
        rows = json.loads((args.out / "devset.json").read_text())
        print_tables(rows, list(dict.fromkeys(r["estimator"] for r in rows)), args.baseline)
        return
    real = args.realdata if (args.realdata / "euroc_v1_02_medium").is_dir() else None
    if real is None:
        print(f"note: no real data at {args.realdata}; simulated cases only", file=sys.stderr)
    todo = cases(real, args.holdout, args.duration, args.case_seed)
    if args.cases:
        wanted = set(args.cases.split(","))
        todo = [c for c in todo if c.name in wanted]
    estimators = dict(map(_estimator_arg, args.estimator)) or default_estimators()
    compile_core(config_from_dict({}).observer)
    sources = _sources_hash()
    saved = args.out / "devset.json"
    before = {
        (r["case"], r["start"], r["estimator"]): r
        for r in (json.loads(saved.read_text()) if args.rescore and saved.is_file() else [])
    }  # --rescore: the last run's rows (run times, failed runs)
    rows: list[dict[str, Any]] = []
    columns: dict[str, None] = {}  # the estimators' columns, in order, with "+smoothed" ones
    for case in todo:
        log, facts = build(case, args.out / "logs", sources)
        try:
            todo_starts = starts(
                args.starts.split(","), facts["truth_start"], args.random_starts, args.seed
            )
        except ValueError as err:
            raise SystemExit(f"devset: {err}") from err
        for label, config in estimators.items():
            for start, initial, drawn in todo_starts:
                cfg = dict(config)
                if initial:
                    cfg["initial"] = {**dict(config.get("initial", {})), **initial}
                out = args.out / "runs" / f"{case.name}.{label}.{start}.lislam.mcap"
                out.parent.mkdir(parents=True, exist_ok=True)
                if args.rescore:
                    key = (case.name, start, label)
                    if not out.is_file():  # a failed run: its row of the last run, if any
                        scored = {"": before[key]} if key in before else {}
                    else:
                        seconds = float(before.get(key, {}).get("seconds", math.nan))
                        scored = score_one(out, case, args.after, seconds)
                else:
                    scored = run_one(log, out, cfg, case, args.after)
                for suffix, r in scored.items():
                    name = label + suffix
                    r.update(case=case.name, start=start, estimator=name, holdout=case.holdout)
                    r.update(drawn)
                    rows.append(r)
                    columns.setdefault(name, None)
                    print(f"  {case.name:26s} {name:18s} {start:8s} {cell(r)} "
                          f"({r['seconds']:.0f} s)", file=sys.stderr, flush=True)  # fmt: skip
    print_tables(rows, list(columns), args.baseline)
    (args.out / "devset.json").write_text(json.dumps(rows, indent=1, sort_keys=True, default=str))


if __name__ == "__main__":
    main()
