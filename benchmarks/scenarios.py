"""Scenario throughput: a robustness check's perturbed runs on the local pool and on Dask.

The runs of ``python -m uuv_dash robust spiral`` under the worked example's perturbation
(+-20 % mass and damping mismatch, a 0.3 m/s current of drawn direction; docs/tuning.md), timed
by the sweep benchmark's loop (``benchmarks.sweep.run``: engines warmed first, then timed in
turns): runs per second on the driver alone, the local pool with 1 and 2 workers and Dask.
"""

from __future__ import annotations

from typing import Any

from benchmarks import sweep
from benchmarks.common import preset
from uuv_dash.studies.batch import Job
from uuv_dash.studies.scenarios import draw, parse_sample

COLUMNS = sweep.COLUMNS
PERTURBATION = ("disturbance.mass_mismatch=-0.2:0.2", "disturbance.damping_mismatch=-0.2:0.2")
CURRENT = 0.3


def jobs(runs: int) -> list[Job]:
    """``runs`` perturbed copies of the spiral, as ``robust`` draws them."""
    sample = [r for text in PERTURBATION for r in parse_sample(text)]
    return [Job(s.config_json) for s in draw(preset("spiral"), sample, runs, 0,
                                             current=CURRENT)]


def run(runs: int, reps: int) -> list[dict[str, Any]]:
    """The ``scenarios`` table: one row per engine."""
    return sweep.run(runs, reps, jobs(runs))
