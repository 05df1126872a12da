"""lislam: offline landmark-inertial SLAM with a synchronous observer.

The Python API for scripts (the CLI is a thin layer over it)::

    from lislam_cli import load_config, run_log
    result = run_log(Path("log.mcap"), config=load_config(Path("config.yaml")))
    print(result.errors.final.reduced_attitude)
"""

from __future__ import annotations

__version__ = "0.1.0"

from .alignment import AlignmentMethod
from .batch import run_batch
from .config import RunConfig, load_config
from .errors import ConfigError, LislamError, LogError, ObserverError, OutputError
from .export import export_tum
from .metrics import Evaluation, EvaluationSettings, evaluate
from .pipeline import RunResult, run_log
from .report import make_report, render_report
from .simlog import write_simulation
from .simulate import Figure8Scenario, PaperScenario, simulate
from .trajectory import RunData, read_run

__all__ = [
    "AlignmentMethod",
    "ConfigError",
    "Evaluation",
    "EvaluationSettings",
    "Figure8Scenario",
    "LislamError",
    "LogError",
    "ObserverError",
    "OutputError",
    "PaperScenario",
    "RunConfig",
    "RunData",
    "RunResult",
    "__version__",
    "evaluate",
    "export_tum",
    "load_config",
    "make_report",
    "read_run",
    "render_report",
    "run_batch",
    "run_log",
    "simulate",
    "write_simulation",
]
