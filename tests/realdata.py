"""Where the real recorded data lives (never copied into the repository).

``$LISLAM_REALDATA`` if set, else ``../shared/realdata`` beside the repository. Tests that
use it skip cleanly when it is absent.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

__all__ = ["REALDATA", "need"]

REALDATA = Path(
    os.environ.get("LISLAM_REALDATA") or Path(__file__).resolve().parents[2] / "shared" / "realdata"
)


def need(*parts: str) -> Path:
    """The path ``REALDATA/parts...``; skips the test when it does not exist."""
    path = REALDATA.joinpath(*parts)
    if not path.exists():
        pytest.skip(f"real data not available: {path}")
    return path
