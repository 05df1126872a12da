"""The compiled kernels' disk cache follows every source they are built from."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from lislam_cli.core import jit
from lislam_cli.observer.compiled import block


class _Cache:
    def __init__(self, where: Path) -> None:
        self._cache_path = str(where)
        self.flushed = 0

    def flush(self) -> None:
        self.flushed += 1


class _Dispatcher:
    def __init__(self, where: Path) -> None:
        self._cache = _Cache(where)

        def kernel() -> None:
            pass

        self.py_func: Any = kernel


def test_a_changed_source_flushes_the_cache_once(tmp_path: Path) -> None:
    a, b = tmp_path / "a.py", tmp_path / "b.py"
    a.write_text("x = 1\n")
    b.write_text("y = 2\n")
    d = _Dispatcher(tmp_path / "cache")
    jit.refresh([d], [a, b])  # no record yet: flushed, recorded
    assert d._cache.flushed == 1
    jit.refresh([d], [a, b])  # unchanged: kept
    assert d._cache.flushed == 1
    b.write_text("y = 3\n")  # a callee's module changed
    jit.refresh([d], [a, b])
    assert d._cache.flushed == 2
    jit.refresh([d], [b, a])  # the order of the sources does not matter
    assert d._cache.flushed == 2


def test_without_a_writable_record_nothing_is_flushed(tmp_path: Path) -> None:
    a = tmp_path / "a.py"
    a.write_text("x = 1\n")
    blocked = tmp_path / "file"
    blocked.write_text("")  # the cache "directory" is a file: nothing can be recorded
    d = _Dispatcher(blocked / "cache")
    jit.refresh([d], [a])
    assert d._cache.flushed == 0
    jit.refresh([object()], [a])  # not a numba dispatcher: ignored


def test_the_real_kernels_have_records() -> None:
    if not jit.HAVE_NUMBA:
        pytest.skip("numba not installed")
    compiled: Any = block.kernel
    where = Path(compiled._cache._cache_path)
    assert list(where.glob("lislam_cli.observer.compiled.block.kernel.lislam-sources"))


def test_the_compile_lock_is_held_across_processes(tmp_path: Path) -> None:
    """A second process waits for the lock the first holds (numba's cache is not safe
    against two writers), and the lock is re-entrant within a process."""
    held = tmp_path / "held"
    code = (
        "import pathlib, time\n"
        "from lislam_cli.core import jit\n"
        "with jit.compile_lock():\n"
        f"    pathlib.Path({str(held)!r}).write_text('x')\n"
        "    time.sleep(2.0)\n"
    )
    proc = subprocess.Popen([sys.executable, "-c", code])
    try:
        deadline = time.monotonic() + 120
        while not held.exists():
            assert time.monotonic() < deadline, "the child never took the lock"
            assert proc.poll() is None, "the child exited early"
            time.sleep(0.05)
        other_free = _lock_is_free(jit.lock_path("another group"))
        start = time.monotonic()
        with jit.compile_lock(), jit.compile_lock():
            waited = time.monotonic() - start
    finally:
        assert proc.wait(timeout=120) == 0
    assert waited > 1.0  # the child held it for 2 s after saying so
    assert other_free  # another kernel group's lock is another file: free meanwhile
    assert jit.lock_path().is_file()
    assert jit.lock_path("another group") != jit.lock_path()


def _lock_is_free(path: Path) -> bool:
    """Whether an exclusive ``flock`` on ``path`` is granted at once (then released)."""
    import fcntl  # noqa: PLC0415 - POSIX only, as the lock

    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o600)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return False
    finally:
        os.close(fd)
    return True
