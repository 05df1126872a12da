"""Diagnosis (``docs/observer.md`` section 7): the star filter started right, without the hand-over.

    python benchmarks/star_from_start.py --out DIR --estimator LABEL=CONFIG.yaml [devset.py options]

``benchmarks/devset.py`` with every configuration that has ``observer: {gains:
information}`` run differently: the star-covariance filter (``inekf.star``) starts at
the first IMU sample from the configuration's ``initial`` (the truth, with ``--starts
truth``) with the covariance ``inekf.initial_std`` (gauge fixed), as ``estimator: inekf``
starts, instead of from the constant-gain observer at the hand-over. Not a configuration
of lislam: a patch of ``run.blocks.make_estimator`` for this measurement (set
``observer.prepass.duration: 0``: the prepass's biases are not used).
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

import lislam_cli.run.blocks as run_blocks
from lislam_cli.inekf.blocks import InekfStart
from lislam_cli.inekf.filter import initial_state
from lislam_cli.observer.blocks import IMU, Block, BlockResult
from lislam_cli.observer.initial import InitialEstimate
from lislam_cli.run.handover import HandoverBlockEstimator

_make = run_blocks.make_estimator


class FromStart(HandoverBlockEstimator):
    """The hand-over's estimator with its filter preset at the first IMU sample."""

    initial = InitialEstimate()

    def run(self, block: Block) -> BlockResult:
        if self.filter is None and not self.events and self.information is not None:
            imu = np.flatnonzero(block.kinds == IMU)
            if len(imu):
                i, t0 = self.initial, int(block.imu_stamps[0])
                s = initial_state(
                    t0, self.information.noise, i.R, np.array(i.velocity),
                    np.array(i.position), np.array(i.gyro_bias), np.array(i.accel_bias),
                )  # fmt: skip
                self._preset = InekfStart(s, np.zeros(6), t0)
        return super().run(block)


def make_estimator(*args: Any, **kwargs: Any) -> Any:
    est = _make(*args, **kwargs)
    if isinstance(est, HandoverBlockEstimator) and est.information is not None:
        est.__class__ = FromStart
        est.initial = args[3]
    return est


if __name__ == "__main__":
    run_blocks.make_estimator = make_estimator  # type: ignore[assignment]
    import devset

    devset.main()
