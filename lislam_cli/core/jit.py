"""The one numba idiom of lislam: ``@jit`` at import, :func:`compile_once` on first use,
and a disk cache invalidated when any source a kernel depends on changes.

numba keys a cached kernel by its own file's timestamp and size only: a kernel that
calls kernels (or reads constants) of other modules would load stale machine code after
an edit of those modules alone. :func:`refresh` records a digest of all the sources a
kernel is built from next to numba's cache and flushes the kernel's cache entries when
the digest differs. Best effort: without numba's cache, or an unwritable cache
directory, it does nothing (numba then compiles as usual).

numba's cache is not safe against concurrent writers: its index is read, extended and
written back, so two processes compiling at once drop each other's entries, and a
:func:`refresh` flush can empty the index another process has just written. Every
compilation runs under :func:`compile_lock`, an inter-process lock (``flock``) per
cache location and kernel group (the observer's, the invariant EKF's, ...): the first of
two concurrent first runs compiles a group, the second waits and then loads its machine
code from the cache, while two processes warming different groups compile at once.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import re
import tempfile
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Any, TypeVar

from lislam_cli.errors import ObserverError

__all__ = [
    "HAVE_NUMBA",
    "KERNELS",
    "backends",
    "compile_lock",
    "compile_once",
    "jit",
    "lock_path",
    "refresh",
    "sources_digest",
]

F = TypeVar("F", bound=Callable[..., Any])

try:  # pragma: no cover - depends on the environment
    import numba

    HAVE_NUMBA = True
except ImportError:  # pragma: no cover
    HAVE_NUMBA = False

KERNELS = "kernels"  # the default kernel group of compile_lock
_compiled: dict[str, Callable[..., Any]] = {}  # kernels compiled by compile_once, by name


def backends() -> tuple[str, ...]:
    """The compiled-core backends available here (``numpy``, the reference, always)."""
    return ("numpy", "numba") if HAVE_NUMBA else ("numpy",)


def jit(f: F) -> F:
    """``numba.njit(cache=True)`` when numba imports; the plain function otherwise."""
    if not HAVE_NUMBA:  # pragma: no cover
        return f
    return numba.njit(cache=True)(f)  # type: ignore[return-value]


def lock_path(group: str = KERNELS) -> Path:
    """The lock file of a kernel group in this process's numba cache (``NUMBA_CACHE_DIR``,
    else the ``__pycache__`` directories beside lislam's sources): one per cache, group
    and user."""
    where = os.environ.get("NUMBA_CACHE_DIR") or str(Path(__file__).resolve().parents[1])
    key = hashlib.sha256(os.path.abspath(where).encode()).hexdigest()[:16]
    uid = os.getuid() if hasattr(os, "getuid") else 0
    slug = re.sub(r"[^a-z0-9]+", "-", group.lower()).strip("-")
    return Path(tempfile.gettempdir()) / f"lislam-jit-{uid}-{key}-{slug}.lock"


@contextlib.contextmanager
def compile_lock(group: str = KERNELS) -> Iterator[None]:
    """Hold the inter-process compile lock of a kernel group (re-entrant within a process).

    Best effort: where ``fcntl`` or the lock file is unavailable, no lock is taken.
    """
    if _held.get(group):
        _held[group] += 1
        try:
            yield
        finally:
            _held[group] -= 1
        return
    try:
        import fcntl  # noqa: PLC0415 - POSIX only

        fd = os.open(lock_path(group), os.O_RDWR | os.O_CREAT, 0o600)
    except (ImportError, OSError):  # pragma: no cover - no fcntl, or no temp directory
        yield
        return
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        _held[group] = 1
        yield
    finally:
        _held.pop(group, None)
        os.close(fd)  # releases the flock


_held: dict[str, int] = {}  # the groups whose lock this process holds, with their depth


def compile_once(
    name: str, source: Callable[[], Callable[..., Any]], sources: Iterable[Path]
) -> Callable[..., Any]:
    """The kernel ``name``, compiled (``numba.njit(cache=True)``) from ``source()`` on first
    use; its disk cache is flushed when any of ``sources`` changed (:func:`refresh`). numba
    compiles (or loads its cache) at the first call: until the kernel has a compiled
    signature, calls hold the group's compile lock (numba's cache is not safe against
    concurrent writers)."""
    kernel = _compiled.get(name)
    if kernel is None:
        if not HAVE_NUMBA:
            raise ObserverError(f"the compiled {name} needs numba (pip install numba)")
        with compile_lock(name):
            dispatcher = numba.njit(cache=True)(source())
            refresh([dispatcher], sources)
        kernel = _compiled[name] = _locked_until_compiled(name, dispatcher)
    return kernel


def _locked_until_compiled(name: str, dispatcher: Any) -> Callable[..., Any]:
    def call(*args: Any) -> Any:
        if dispatcher.signatures:
            return dispatcher(*args)
        with compile_lock(name):
            return dispatcher(*args)

    call.__doc__ = dispatcher.__doc__
    return call


def sources_digest(sources: Iterable[Path]) -> str:
    """SHA-256 of the sources' bytes, in name order."""
    h = hashlib.sha256()
    for path in sorted(sources, key=lambda p: p.name):
        h.update(path.name.encode())
        h.update(path.read_bytes())
    return h.hexdigest()


def refresh(dispatchers: Iterable[Any], sources: Iterable[Path]) -> None:
    """Flush the disk cache of each numba dispatcher whose sources changed since."""
    digest = sources_digest(sources)
    for d in dispatchers:
        cache = getattr(d, "_cache", None)
        where = getattr(cache, "_cache_path", None)
        func = getattr(d, "py_func", None)
        if cache is None or where is None or func is None:
            continue
        name = re.sub(r"[^A-Za-z0-9_.]", "_", f"{func.__module__}.{func.__qualname__}")
        marker = Path(where) / f"{name}.lislam-sources"
        try:
            old = marker.read_text(encoding="ascii")
        except (OSError, UnicodeDecodeError):
            old = None
        if old == digest:
            continue
        try:  # first the record: where it cannot be written, numba cannot cache either
            marker.parent.mkdir(parents=True, exist_ok=True)
            marker.write_text(digest, encoding="ascii")
        except OSError:
            continue
        cache.flush()
