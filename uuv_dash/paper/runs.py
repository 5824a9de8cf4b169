"""What a reproduction produces: runs and checked claims, read by ``reproduce`` and ``report``."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from uuv_dash.config import RunConfig
from uuv_dash.sim import StepRecord


@dataclass(frozen=True)
class Run:
    """One scenario under one controller."""

    scenario: str
    controller: str
    cfg: RunConfig
    records: list[StepRecord]
    metrics: dict[str, Any]


@dataclass(frozen=True)
class Claim:
    """One qualitative statement of the paper, checked against a measured number."""

    text: str
    passed: bool
    measured: str
    margin: float = 0.0
    """How far inside the claim the number is, relative to its threshold: > 0 where it holds,
    < 0 by how much it fails (a graded constraint for the calibration)."""
