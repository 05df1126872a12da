"""Test configuration: deterministic hypothesis runs (same examples on every machine)."""

from __future__ import annotations

from hypothesis import settings

settings.register_profile("lislam", derandomize=True, deadline=None, database=None)
settings.load_profile("lislam")
