"""lislam: offline landmark-inertial SLAM with a synchronous observer.

The Python API for scripts (the CLI is a thin layer over it)::

    from lislam_cli import load_config, run_log
    result = run_log(Path("log.mcap"), config=load_config(Path("config.yaml")))
    print(result.errors.final.reduced_attitude)
"""

from __future__ import annotations

__version__ = "0.1.0"

from .config import RunConfig, load_config
from .errors import ConfigError, LislamError, LogError, ObserverError, OutputError
from .pipeline import RunResult, run_log
from .simlog import write_simulation
from .simulate import Figure8Scenario, PaperScenario, simulate

__all__ = [
    "ConfigError",
    "Figure8Scenario",
    "LislamError",
    "LogError",
    "ObserverError",
    "OutputError",
    "PaperScenario",
    "RunConfig",
    "RunResult",
    "__version__",
    "load_config",
    "run_log",
    "simulate",
    "write_simulation",
]
