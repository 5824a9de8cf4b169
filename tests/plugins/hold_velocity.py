"""A controller that lives outside the package: it commands the reference velocity nu_d(t),
ignoring the pose (open loop in position). Importing this module registers it as
``hold-reference``; a subprocess gets it through ``UUV_DASH_PLUGINS=hold_velocity`` with this
folder on ``PYTHONPATH``."""

from __future__ import annotations

import numpy as np

from uuv_dash.config import RunConfig
from uuv_dash.controllers import OuterResult, register
from uuv_dash.reference import Reference

NAME = "hold-reference"


class HoldReference:
    """nu_c(t) = nu_d(t): the feedforward alone."""

    def __init__(self, cfg: RunConfig) -> None:
        self.steps = 0
        self.configured = 0

    def configure(self, cfg: RunConfig) -> None:
        self.configured += 1

    def reset(self) -> None:
        self.steps = 0

    def step(self, t: float, eta: np.ndarray, nu_prev: np.ndarray,
             reference: Reference) -> OuterResult:
        self.steps += 1
        _, _, nu_d = reference.at(t)
        return OuterResult(np.array(nu_d, dtype=float), status="ok")


register(NAME, HoldReference, sections=(), help="command the reference velocity (tests)")
