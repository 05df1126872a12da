"""A run's scores with its estimates moved in time: how much of a score is the truth's clock.

    python benchmarks/clock_shift.py OUTPUT.lislam.mcap... [--shift MS]... [--json FILE]

The development set's scorer (``evaluation.scoring``: tilt, body velocity, 4-DoF ATE, map
error and shape) of each ``lislam run`` output with ground truth, for its estimate and, when
there is one, its smoother's output: at the log's own stamps, and with every estimate moved
by ``time_shift`` (the estimate stamped ``t`` meets the truth at ``t + shift``) — by each
``--shift`` and, when the smoother estimated a detection time offset, by minus the
detections' whole offset (``detections.time_offset`` plus the smoother's): a detection
stamped ``t`` was taken at IMU time ``t + offset``, so where the truth is on the
detections' clock (every log ``lislam simulate euroc`` makes from a recording whose IMU
lags its motion capture, e.g. BROAD's 4.4 ms), moving the estimates by ``-offset`` puts
them on the truth's clock. Nothing is fitted to the truth here: the shifts are given or
the run's own (``docs/smoother.md``, "The truth's clock")."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import yaml

from lislam_cli.evaluation.output import RunData, read_run
from lislam_cli.evaluation.scoring import RunScore, score_data


def detection_offset(run: RunData) -> float | None:
    """The detections' whole time offset [s] of a run (the configured
    ``detections.time_offset`` plus the smoother's estimate): a detection stamped ``t`` was
    taken at IMU time ``t + offset``. None when the smoother did not estimate one."""
    info = run.info
    record = info.smoother
    if record is None or record.time_offset_ms is None or not math.isfinite(record.time_offset_ms):
        return None
    config = yaml.safe_load(info.config_yaml) or {}
    configured = float((config.get("detections") or {}).get("time_offset", 0.0))
    return configured + record.time_offset_ms * 1e-3


def shifts(offset: float | None, given: list[float]) -> list[tuple[str, float]]:
    """The shifts [s] to score at, labelled: none, each given one [ms], and minus the
    detections' time offset [s] when there is one."""
    out = [("log stamps", 0.0)] + [(f"{ms:+g} ms", ms * 1e-3) for ms in given]
    if offset is not None:
        out.append((f"-offset ({-offset * 1e3:+.3f} ms)", -offset))
    return out


def cell(s: RunScore) -> str:
    """tilt / body velocity / ATE / map / shape, as the development set's tables."""
    if not s.finite:
        return "**NaN**"
    return (
        f"{s.tilt_deg:.3f}° / {s.body_velocity:.4f} / {s.ate_4dof:.4f} / "
        f"{s.map_error * 100:.2f} / {s.map_shape * 100:.2f}"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("outputs", type=Path, nargs="+", help="lislam run outputs with ground truth")
    ap.add_argument("--shift", type=float, action="append", default=[], help="[ms]")
    ap.add_argument("--after", type=float, default=10.0, help="scores from this time on [s]")
    ap.add_argument("--json", type=Path, help="also write the rows here")
    args = ap.parse_args()
    rows: list[dict[str, object]] = []
    print("| output | estimate | shift | tilt / body velocity [m/s] / ATE [m] / map / shape [cm] |")
    print("|---|---|---|---|")
    for path in args.outputs:
        run = read_run(path)  # once: every shift scores the same reading
        for label, shift in shifts(detection_offset(run), args.shift):
            for which, s in score_data(run, args.after, time_shift=shift).items():
                print(f"| {path.name} | {which} | {label} | {cell(s)} |")
                rows.append(
                    {"output": str(path), "estimate": which, "shift": shift, "label": label}
                    | {k: v for k, v in vars(s).items() if k != "rest_span"}
                )
    if args.json is not None:
        args.json.write_text(json.dumps(rows, indent=1) + "\n")


if __name__ == "__main__":
    main()
