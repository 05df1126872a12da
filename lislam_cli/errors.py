"""The exception hierarchy: one root, one subclass per layer.

Library code raises these; the CLI maps each to an exit code and one line of text.
"""

from __future__ import annotations

__all__ = [
    "ConfigError",
    "LislamError",
    "LogError",
    "ObserverError",
    "OutputError",
]


class LislamError(Exception):
    """Root of every error lislam raises on purpose."""


class ConfigError(LislamError):
    """Bad usage or configuration: unknown key, wrong type, inadmissible gain."""


class LogError(LislamError):
    """An input log that cannot be read or is unsuitable (missing topic, bad message)."""


class OutputError(LislamError):
    """An output that cannot be written (exists, unwritable, equals the input)."""


class ObserverError(LislamError):
    """The estimator was asked for something it cannot do (inadmissible gains for n)."""
