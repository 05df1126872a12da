"""Test configuration: deterministic hypothesis runs (same examples on every machine),
and the compiled observer core compiled once before any test (on a fresh install the
first compilation takes about half a minute; the CLI would announce it in its output)."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import pytest
from hypothesis import settings

from lislam_cli.config.runconfig import RunConfig
from lislam_cli.core import exact, jit
from lislam_cli.logs.mcap_index import compile_scan
from lislam_cli.observer.blocks import compile_core
from lislam_cli.run import pipeline
from lislam_cli.smoother import solve

settings.register_profile("lislam", derandomize=True, deadline=None, database=None)
settings.load_profile("lislam")


@pytest.fixture(scope="session", autouse=True)
def _compiled_core() -> None:
    """What ``lislam run``'s compile step compiles (``cli._compile``), once per session:
    on a cold cache the in-process CLI tests would otherwise compile the record scan and
    ``core.exact`` on first use, and print the CLI's "compiling" note into their output."""
    with jit.compile_lock():
        compile_core(RunConfig().observer)
        compile_scan()
        exact.warm()


@pytest.fixture(scope="session", autouse=True)
def _smoother_off_by_default() -> Iterator[None]:
    """``smoother.enabled: null`` means off in the tests (as without the ``smooth``
    extra), so the observer's tests keep their outputs and run time whether or not gtsam
    is installed; the smoother's tests turn it back on (:func:`real_smoother_availability`)."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(pipeline, "smoother_available", lambda: False)
        yield


@contextmanager
def real_smoother_availability() -> Iterator[None]:
    """Within: the smoother on by default again when gtsam is installed."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(pipeline, "smoother_available", solve.available)
        yield
