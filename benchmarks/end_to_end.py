"""Issues 6 and 13: ``lislam run`` end to end against the read floor, and its peak RSS.

    python benchmarks/end_to_end.py [--durations 3600] [--formats mcap ros1 ros2-sqlite3]
        [--workdir DIR] [--repeat 1] [--sqlite3-from-mcap]

For each duration and format a figure-eight log is generated (``lislam simulate figure8
--duration D --format F``: IMU 200 Hz, frames 20 Hz, ground truth; kept in ``--workdir``
for the next run): an MCAP file, a ROS 1 bag, a ROS 2 sqlite3 bag directory (with
``--sqlite3-from-mcap`` the MCAP log's messages copied into one, in seconds: the same
messages, as checked on the 10-minute bag). Then, each
in its own fresh process, measured with ``os.wait4`` (CPU time user + sys, wall time,
peak RSS):

* floor: read and decode every message of the log with rosbags' ``AnyReader`` and do
  nothing else;
* run: ``lislam run LOG -o OUT --force --no-smooth`` (output writing included; the
  smoother, when gtsam is installed, is measured by ``benchmarks/smoother.py``'s runs).

The ratios run / floor are of the same run of this script; CPU time is the figure that
matters on a shared machine (wall time is printed too).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

FLOOR = """
import sys
from pathlib import Path
from rosbags.highlevel import AnyReader
n = 0
with AnyReader([Path(sys.argv[1])]) as reader:
    for connection, _, raw in reader.messages():
        reader.deserialize(raw, connection.msgtype)
        n += 1
print(n)
"""
CLI = "from lislam_cli.cli import main; main()"


@dataclass(frozen=True)
class Measure:
    cpu: float  # [s] user + sys
    wall: float  # [s]
    rss_mb: float  # peak resident set [MB]
    output: str


def measure(args: list[str]) -> Measure:
    """Run ``python args`` in a fresh process; its CPU time, wall time and peak RSS."""
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    start = time.perf_counter()
    proc = subprocess.Popen(
        [sys.executable, *args], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=env
    )
    assert proc.stdout is not None
    out = proc.stdout.read().decode()
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - start
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode != 0:
        raise SystemExit(f"{args} failed ({proc.returncode}):\n{out}")
    return Measure(usage.ru_utime + usage.ru_stime, wall, usage.ru_maxrss / 1024.0, out)


#: The log's name after ``figure8-<D>s`` for each format (a ROS 2 bag is a directory).
SUFFIXES = {"mcap": ".mcap", "ros1": ".bag", "ros2-sqlite3": "-sqlite3", "ros2-mcap": "-mcap"}


def convert_to_sqlite3(source: Path, target: Path) -> int:
    """A ROS 2 sqlite3 bag of an MCAP file's messages, their CDR bytes copied (rosbags'
    reader and writer): the bag ``lislam simulate --format ros2-sqlite3`` writes, but for
    its metadata's custom data, in seconds instead of minutes. The number of messages."""
    # imported here: a child's peak RSS (ru_maxrss) starts from this process's at the fork
    from rosbags.highlevel import AnyReader  # noqa: PLC0415
    from rosbags.rosbag2 import StoragePlugin, Writer  # noqa: PLC0415

    sys.path.insert(0, str(ROOT))
    from lislam_cli.msgs import typestore as schemas  # noqa: PLC0415

    store = schemas.typestore()
    tmpdir = target.with_name(target.name + ".tmp")  # the bag inside has the target's name
    tmpdir.mkdir()
    tmp = tmpdir / target.name
    n = 0
    with AnyReader([source], default_typestore=store) as reader:
        writer = Writer(tmp, version=9, storage_plugin=StoragePlugin.SQLITE3)
        with writer:
            conns = {
                c.id: writer.add_connection(c.topic, c.msgtype, typestore=store)
                for c in reader.connections
            }
            for connection, log_time, raw in reader.messages():
                writer.write(conns[connection.id], log_time, raw)
                n += 1
    tmp.rename(target)
    tmpdir.rmdir()
    return n


def log_for(duration: float, workdir: Path, fmt: str = "mcap", from_mcap: bool = False) -> Path:
    """The figure-eight log of ``duration`` seconds in ``fmt`` (generated once, then reused;
    ``from_mcap``: a sqlite3 bag converted from the MCAP log)."""
    path = workdir / f"figure8-{duration:g}s{SUFFIXES[fmt]}"
    if not path.exists() and from_mcap and fmt == "ros2-sqlite3":
        start = time.process_time()
        n = convert_to_sqlite3(log_for(duration, workdir), path)
        cpu = time.process_time() - start
        print(f"  converted {path.name} from MCAP ({n} messages) in {cpu:.1f} s CPU", flush=True)
    if not path.exists():
        args = ["simulate", "figure8", "--duration", f"{duration:g}", "--format", fmt]
        m = measure(["-c", CLI, *args, "-o", str(path)])
        print(f"  generated {path.name} in {m.cpu:.1f} s CPU ({m.wall:.1f} s wall)", flush=True)
    return path


def bench(
    duration: float, workdir: Path, repeat: int, fmt: str = "mcap", from_mcap: bool = False
) -> dict[str, Measure]:
    log = log_for(duration, workdir, fmt, from_mcap)
    out = workdir / f"{log.name}.lislam.mcap"
    results: dict[str, Measure] = {}
    for _ in range(repeat):  # best of `repeat`, floor and run alternated
        for name, args in (
            ("floor", ["-c", FLOOR, str(log)]),
            ("run", ["-c", CLI, "run", str(log), "-o", str(out), "--force", "--no-smooth"]),
        ):
            m = measure(args)
            if name not in results or m.cpu < results[name].cpu:
                results[name] = m
    return results


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--durations", type=float, nargs="+", default=[3600.0])
    parser.add_argument("--formats", nargs="+", default=["mcap"], choices=sorted(SUFFIXES))
    parser.add_argument("--workdir", type=Path, default=Path("/tmp/lislam-bench"))
    parser.add_argument("--repeat", type=int, default=1)
    parser.add_argument(
        "--sqlite3-from-mcap",
        action="store_true",
        help="make a missing ROS 2 sqlite3 log by copying the MCAP log's messages "
        "(simulating a 1-hour bag takes minutes)",
    )
    a = parser.parse_args()
    a.workdir.mkdir(parents=True, exist_ok=True)
    print(
        f"python {sys.version.split()[0]}, {os.cpu_count()} cores, "
        f"load average {os.getloadavg()[0]:.1f}"
    )
    rows = []
    for d in a.durations:
        for fmt in a.formats:
            r = bench(d, a.workdir, a.repeat, fmt, a.sqlite3_from_mcap)
            floor, run = r["floor"], r["run"]
            if fmt == a.formats[0]:
                rows.append((d, floor, run))
            print(
                f"{d:>7g} s {fmt:<12}: floor {floor.cpu:8.1f} s CPU ({floor.wall:6.1f} wall, "
                f"{floor.rss_mb:6.0f} MB) | run {run.cpu:8.1f} s CPU ({run.wall:6.1f} wall, "
                f"{run.rss_mb:6.0f} MB) | run/floor {run.cpu / floor.cpu:5.2f}x CPU, "
                f"{run.wall / floor.wall:5.2f}x wall (target <= 1.5x); "
                f"load average {os.getloadavg()[0]:.1f}",
                flush=True,
            )
    if len(rows) > 1:
        base = rows[0][2].rss_mb
        for d, _, run in rows[1:]:
            print(
                f"peak RSS of run: {d:g} s log {run.rss_mb - base:+.0f} MB against the "
                f"{rows[0][0]:g} s log (target within 50 MB)"
            )


if __name__ == "__main__":
    main()
