"""A recording (``uuv_dash.recording``) as the dashboard draws it: snapshots at any time.

:class:`ReplayData` holds a recording read back, with the MPC's predicted path of every period
(from the recording's scene). :meth:`ReplayData.snapshot` builds the very
:class:`~uuv_dash.dashboard.runner.Snapshot` the live run publishes, as the run stood at time
``t``: the same scene and plots then draw a replay, and :meth:`ReplayData.view` is a recorded
run as the comparison ghost beside a live one. :class:`ReplayClock` is the replay's time: a
position in the recording that advances at a speed while playing. Nothing here imports viser.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass

import numpy as np

from uuv_dash import config
from uuv_dash.dashboard.history import RunView
from uuv_dash.dashboard.runner import Snapshot
from uuv_dash.metrics import limit_violations
from uuv_dash.recording.reader import RecordingError, read_recording
from uuv_dash.vehicle import ssa

Array = np.ndarray
WINDOW, TRAIL = 300, 4000
"""Periods in the plots' window and points in the trail: the live run's (``RunHistory``)."""
REPLAY_SPEEDS = (0.25, 0.5, 1.0, 2.0, 4.0, 10.0)
"""Replay speeds offered (multiples of the recording's own time)."""
_OK = ("ok", "solved")


def _predictions(path: str, times: Array) -> list[Array | None]:
    """The ``prediction`` entity of every period's scene update, as NED poses (k, 3) (None
    where the controller has none), aligned with ``times`` (n,) by log time."""
    from mcap.reader import make_reader

    from uuv_dash.recording.writer import log_time

    by_time: dict[int, Array | None] = {}
    with open(path, "rb") as f:
        for _, _, message in make_reader(f).iter_messages(topics=["/scene"]):
            for entity in json.loads(message.data).get("entities", ()):
                if entity.get("id") != "prediction":
                    continue
                pts = entity["lines"][0]["points"] if entity.get("lines") else []
                enu = np.array([[p["x"], p["y"], p["z"]] for p in pts], dtype=float)
                # ENU (x east, y north, z up) -> NED
                by_time[message.log_time] = (np.stack([enu[:, 1], enu[:, 0], -enu[:, 2]], axis=1)
                                             if len(enu) else None)
    return [by_time.get(log_time(float(t))) for t in times]


def _readonly(a: Array) -> Array:
    a = np.array(a, dtype=float)
    a.flags.writeable = False
    return a


class ReplayData:
    """A recording loaded for replay. Raises :class:`RecordingError` (one line) for a file
    that is not one of our recordings, or whose config cannot be used."""

    def __init__(self, path: str | os.PathLike[str], name: str | None = None) -> None:
        path = os.fspath(path)
        self.name = name or os.path.basename(path)
        rec = read_recording(path)
        if len(rec) == 0:
            raise RecordingError(f"{self.name}: a recording without control periods")
        try:
            self.cfg = config.loads(json.dumps(rec.config))
        except config.ConfigError as err:
            raise RecordingError(f"{self.name}: its config cannot be used here: {err}") from None
        a = rec.arrays
        self.arrays = a
        self.metrics = rec.metrics
        self.t = _readonly(a["t"])
        self.start = np.asarray(self.cfg.initial_state.eta, dtype=float)
        self.predicted = _predictions(path, self.t)
        error = a["eta_d"] - a["eta"]
        error[:, 3] = ssa(error[:, 3])
        self.error = _readonly(error)
        viol = limit_violations(a["nu_cmd"], a["dnu_cmd"], self.cfg.limits)
        self.violations = np.cumsum(np.asarray(viol, dtype=np.int64))
        self.not_solved = np.cumsum([s.lower() not in _OK for s in a["status"]])
        peak = np.abs(np.nan_to_num(a["thrust"]))
        self.peak_each = peak.max(axis=1)
        self.peak = np.maximum.accumulate(self.peak_each)
        self.peak_at = peak.argmax(axis=1)
        self.reference_path = _readonly(a["eta_d"][:, :3])
        self.seeks = 0

    @property
    def duration(self) -> float:
        """Simulation time of the last period, s."""
        return float(self.t[-1])

    @property
    def period(self) -> float:
        return float(self.cfg.mpc.sample_time)

    def index(self, t: float) -> int:
        """The last period recorded at or before ``t`` (-1 before the first)."""
        return int(np.searchsorted(self.t, t + 1e-9, side="right")) - 1

    def view(self, t: float, around: bool = False) -> RunView:
        """The run as it stood at time ``t`` (s): the live run's window and trail.

        ``around``: the plots' window holds the periods around ``t`` (``WINDOW`` of them, ``t``
        in the middle where the recording allows) and ``now`` marks ``t`` in it, for the
        replay's cursor; otherwise it ends at ``t`` (the comparison ghost beside a live run,
        which must not show the recording's future)."""
        k = self.index(t)
        a, hi = self.arrays, k + 1
        lo, end, now = max(0, hi - WINDOW), hi, None
        if around and k >= 0:
            lo = max(0, min(k - WINDOW // 2, len(self.t) - WINDOW))
            end, now = min(len(self.t), lo + WINDOW), k - lo

        def win(name: str) -> Array:
            return _readonly(a[name][lo:end])

        trail = np.vstack([self.start[None, :3], a["eta"][max(0, hi - TRAIL + 1):hi, :3]])
        solve = a["solve_time_ms"][max(0, hi - 600):hi] / 1e3
        step = a["step_time_ms"][max(0, hi - 600):hi] / 1e3
        finite = solve[np.isfinite(solve)]
        steps = step[np.isfinite(step)]
        p50, p95 = np.percentile(finite, [50, 95]) if len(finite) else (np.nan, np.nan)
        s50, s95 = np.percentile(steps, [50, 95]) if len(steps) else (np.nan, np.nan)
        binding = (np.mean(a["limits_active"][max(0, hi - 600):hi], axis=0) if hi
                   else np.zeros((2, 4)))
        pred = self.predicted[k] if k >= 0 else None
        every = a["solve_time_ms"][:hi]
        return RunView(
            controller=self.cfg.controller, t=win("t"), eta=win("eta"), eta_d=win("eta_d"),
            nu=win("nu"), nu_d=win("nu_d"), nu_cmd=win("nu_cmd"), dnu_cmd=win("dnu_cmd"),
            thrust=win("thrust"), error=_readonly(self.error[lo:end]), trail=_readonly(trail),
            predicted=None if pred is None else _readonly(pred), steps=hi,
            solve_p50=float(p50), solve_p95=float(p95),
            solve_max=float(np.nanmax(every)) / 1e3 if np.isfinite(every).any() else np.nan,
            step_p50=float(s50), step_p95=float(s95),
            status=a["status"][k] if k >= 0 else "",
            not_solved=int(self.not_solved[k]) if k >= 0 else 0, failures=0,
            violations=int(self.violations[k]) if k >= 0 else 0,
            peak_thrust=float(self.peak[k]) if k >= 0 else 0.0,
            peak_thruster=int(self.peak_at[int(np.argmax(self.peak_each[:hi]))]) if hi else 0,
            halted="",
            limits_binding=_readonly(binding), tau=win("tau"),
            tau_delivered=win("tau_delivered"), now=now)

    def snapshot(self, t: float, seq: int, playing: bool, speed: float) -> Snapshot:
        """What the dashboard draws of the recording at time ``t``. ``seq`` must change
        whenever ``t`` does (the plots skip a seq they drew); ``run_id`` changes with every
        seek back (the scene then redraws the trail)."""
        t = min(max(t, 0.0), self.duration)
        return Snapshot(
            seq=seq, run_id=-1 - self.seeks, cfg=self.cfg, cfg_version=0,
            preset=f"replay: {self.name}", t=t, playing=playing, done=t >= self.duration,
            speed=speed, rtf=speed if playing else 0.0, main=self.view(t, around=True),
            ghost=None,
            reference_path=self.reference_path, halted="", loop=False)


@dataclass
class ReplayClock:
    """The replay's position ``t`` (s) in a recording of ``duration`` s: advances by wall time
    times ``speed`` while ``playing`` and pauses at the end."""

    duration: float
    t: float = 0.0
    playing: bool = False
    speed: float = 1.0
    _last: float | None = None

    def tick(self, now: float) -> float:
        """Advance to wall time ``now`` (s, monotonic); returns ``t``."""
        if self.playing and self._last is not None:
            self.t = min(self.duration, self.t + (now - self._last) * self.speed)
            if self.t >= self.duration:
                self.playing = False
        self._last = now
        return self.t

    def play(self) -> None:
        if self.t >= self.duration:
            self.t = 0.0  # play again from the start
        self.playing = True
        self._last = None

    def seek(self, t: float) -> None:
        self.t = min(max(float(t), 0.0), self.duration)
        self._last = None
