"""The status line: playing, compiling, and the rate after the end of a run."""

from __future__ import annotations

import dataclasses

import numpy as np

from uuv_dash.config import RunConfig
from uuv_dash.dashboard.history import RunHistory
from uuv_dash.dashboard.runner import Snapshot
from uuv_dash.dashboard.status import status_markdown


def _snap(**changes: object) -> Snapshot:
    base = Snapshot(seq=1, run_id=1, cfg=RunConfig(), cfg_version=0, preset="spiral", t=5.0,
                    playing=True, done=False, speed=1.0, rtf=0.98,
                    main=RunHistory("mpc-smc").view(), ghost=None,
                    reference_path=np.zeros((2, 3)), halted="")
    return dataclasses.replace(base, **changes)


def test_rate_while_playing_and_after_the_end() -> None:
    assert "playing, speed x1, achieved 0.98x real time" in status_markdown(_snap())
    finished = _snap(playing=False, done=True, rtf=0.0, last_rtf=1.01, t=30.0)
    assert "finished, speed x1, last achieved 1.01x real time" in status_markdown(finished)
    never = _snap(playing=False, rtf=0.0)
    assert "paused, speed x1, achieved –" in status_markdown(never)
    assert "0.00x" not in status_markdown(finished) + status_markdown(never)


def test_compiling_and_loop_are_shown() -> None:
    text = status_markdown(_snap(playing=False, rtf=0.0, compiling=True, loop=True))
    assert "compiling numeric kernels (once after an install), speed x1, loop" in text
