"""Issue 13: ``lislam run`` on ROS 1 bags against the read floor, chunk path and message path.

    python benchmarks/ros1.py [--durations 600] [--bags A.bag ...] [--workdir DIR] [--repeat 1]

For each duration a figure-eight ROS 1 bag is generated (``lislam simulate figure8
--format ros1 --duration D``: IMU 200 Hz, frames 20 Hz, ground truth; kept in
``--workdir``); ``--bags`` adds existing bags (e.g. a semi-real EuRoC bag). Then, each
in its own fresh process (CPU time user + sys, wall time, peak RSS, as
``benchmarks/end_to_end.py``):

* raw: every message's bytes with rosbags' ``AnyReader``, nothing decoded;
* floor: every message read and deserialised with ``AnyReader``;
* before: ``lislam run`` message by message (``pipeline.CHUNKED_READ = False``);
* after: ``lislam run`` as shipped (indexed bags chunk by chunk, ``run.chunks``).

Both runs are ``--no-smooth`` (the smoother, when gtsam is installed, is measured by
``benchmarks/smoother.py``), as in ``benchmarks/end_to_end.py``.

Both runs write the same bytes (checked here by SHA-256). Ratios are of the same run of
this script.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from end_to_end import CLI, FLOOR, Measure, measure

RAW = """
import sys
from pathlib import Path
from rosbags.highlevel import AnyReader
n = 0
with AnyReader([Path(sys.argv[1])]) as reader:
    for _ in reader.messages():
        n += 1
print(n)
"""
MESSAGE_PATH = (
    "from lislam_cli.run import pipeline; pipeline.CHUNKED_READ = False; "
    "from lislam_cli.cli import main; main()"
)


def bag_for(duration: float, workdir: Path) -> Path:
    """The figure-eight ROS 1 bag of ``duration`` seconds (generated once, then reused)."""
    path = workdir / f"figure8-{duration:g}s.bag"
    if not path.exists():
        args = ["simulate", "figure8", "--duration", f"{duration:g}", "--format", "ros1"]
        m = measure(["-c", CLI, *args, "-o", str(path)])
        print(f"  generated {path.name} in {m.cpu:.1f} s CPU ({m.wall:.1f} s wall)", flush=True)
    return path


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def bench(bag: Path, workdir: Path, repeat: int) -> dict[str, Measure]:
    outs = {k: workdir / f"{bag.stem}.{k}.lislam.mcap" for k in ("before", "after")}
    results: dict[str, Measure] = {}
    for _ in range(repeat):  # best of `repeat`, all four alternated
        for name, args in (
            ("raw", ["-c", RAW, str(bag)]),
            ("floor", ["-c", FLOOR, str(bag)]),
            ("before", ["-c", MESSAGE_PATH, "run", str(bag), "-o", str(outs["before"])]),
            ("after", ["-c", CLI, "run", str(bag), "-o", str(outs["after"])]),
        ):
            m = measure([*args, "--force", "--no-smooth"] if name in outs else args)
            if name not in results or m.cpu < results[name].cpu:
                results[name] = m
    same = _sha(outs["before"]) == _sha(outs["after"])
    if not same:
        raise SystemExit(f"{bag}: the chunk path and the message path wrote different bytes")
    return results


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--durations", type=float, nargs="*", default=[600.0])
    parser.add_argument("--bags", type=Path, nargs="*", default=[])
    parser.add_argument("--workdir", type=Path, default=Path("/tmp/lislam-bench"))
    parser.add_argument("--repeat", type=int, default=1)
    a = parser.parse_args()
    a.workdir.mkdir(parents=True, exist_ok=True)
    print(f"python {sys.version.split()[0]}, {os.cpu_count()} cores")
    bags = [bag_for(d, a.workdir) for d in a.durations] + list(a.bags)
    for bag in bags:
        r = bench(bag, a.workdir, a.repeat)
        floor = r["floor"]
        print(f"{bag.name} ({bag.stat().st_size / 1e6:.1f} MB), CPU s (wall s), x floor CPU:")
        for name in ("raw", "floor", "before", "after"):
            m = r[name]
            print(
                f"  {name:<6} {m.cpu:8.2f} ({m.wall:7.2f})  {m.cpu / floor.cpu:5.2f}x  "
                f"{m.rss_mb:6.0f} MB",
                flush=True,
            )
        print("  before and after wrote the same bytes (sha256)")


if __name__ == "__main__":
    main()
