"""What goes in and out of the simulation thread (``runner``): the immutable :class:`Snapshot`
it publishes, the :class:`Notice` messages for the browsers, and the typed commands any thread
queues for it (applied at a step boundary).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from uuv_dash.config import RunConfig
from uuv_dash.dashboard.history import RunView

Array = np.ndarray


@dataclass(frozen=True)
class Notice:
    """A message for every watching browser (the render loop turns it into a notification)."""

    title: str
    body: str
    level: str = "info"
    """``info``, ``warning`` or ``error``."""


@dataclass(frozen=True)
class Snapshot:
    """Everything the render loop draws, published by the simulation thread; never mutated."""

    seq: int
    """Increases with every publish; equal seq means nothing changed."""
    run_id: int
    """Increases on every reset or config load (the scene clears its trails)."""
    cfg: RunConfig
    """The config the main run is running with."""
    cfg_version: int
    """Increases whenever the running config changes."""
    preset: str
    t: float
    """Simulation time, s."""
    playing: bool
    done: bool
    speed: float | None
    """Real-time multiplier, None for as fast as possible."""
    rtf: float
    """Achieved real-time factor over the last ~2 s of wall time (0 when paused)."""
    main: RunView
    ghost: RunView | None
    reference_path: Array
    """(n, 3) the whole reference path, sampled evenly from 0 to the duration (earth frame, m)."""
    halted: str
    """Why the main run stopped ("" while healthy)."""
    last_rtf: float = float("nan")
    """The achieved real-time factor when the run last played (NaN if it never has)."""
    loop: bool = False
    """Replay from t = 0 at the end of the run."""
    compiling: bool = False
    """The numeric kernels are being compiled (or loaded) before the first step."""

    @property
    def control_period(self) -> float:
        """The outer-loop period T, s."""
        return self.cfg.mpc.sample_time


# --- commands: queued by any thread, applied by the simulation thread at a step boundary -------


@dataclass(frozen=True)
class Play:
    pass


@dataclass(frozen=True)
class Pause:
    pass


@dataclass(frozen=True)
class Step:
    n: int = 1


@dataclass(frozen=True)
class Reset:
    pass


@dataclass(frozen=True)
class Speed:
    speed: float | None


@dataclass(frozen=True)
class Load:
    cfg: RunConfig
    preset: str


@dataclass(frozen=True)
class Compare:
    controller: str | None


@dataclass(frozen=True)
class Loop:
    on: bool


Command = Play | Pause | Step | Reset | Speed | Load | Compare | Loop
