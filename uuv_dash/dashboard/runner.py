"""The one simulation thread: typed command queue, pending config, pacing and snapshots.

Threads and ownership:

* The runner's thread alone owns the :class:`~uuv_dash.sim.Simulation` objects (the main run
  and an optional comparison run stepped in lock-step from the same start and disturbances).
* Any other thread (viser's callback pool, the render loop, tests) talks to it through
  :meth:`SimRunner.propose` (a config change, validated *before* it is accepted, so the running
  config never becomes invalid) and the command methods (:meth:`play`, :meth:`pause`, ...),
  which only queue a typed command. The thread applies both at a step boundary.
* The thread publishes an immutable :class:`Snapshot`; readers take it with :meth:`snapshot`.
  It never touches the GUI, so it can never fire a widget callback. (``Snapshot``, ``Notice``
  and the commands are in ``messages``; ``Snapshot`` and ``Notice`` are importable from here.)

Behaviour at the end of a run: with ``loop`` on (the dashboard's default) the runner replays
the scenario from t = 0, so the vehicle never sits still while the user tunes; with it off it
pauses when the simulation reaches ``sim.duration`` (a notice says so), and *Play* restarts
from t = 0. A diverged plant state (``divergence``) or an exception in a step pauses the run
with a notice; *Reset* recovers.
"""

from __future__ import annotations

import queue
import sys
import threading
import time
import traceback
from collections import deque
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from uuv_dash.changes import Change, classify
from uuv_dash.config import CONTROLLER_NAMES, RunConfig, with_values
from uuv_dash.dashboard import messages as msg
from uuv_dash.dashboard.history import RunHistory
from uuv_dash.dashboard.messages import Notice, Snapshot
from uuv_dash.sim import Simulation

Array = np.ndarray
SPEEDS = (0.25, 0.5, 1.0, 2.0, 5.0, 10.0)
"""Allowed real-time multipliers; ``None`` means as fast as possible."""


MAX_STEP = 1000
"""Largest single-step burst: 100 s of simulation, a fraction of a second of compute."""
REFERENCE_POINTS_MIN, REFERENCE_POINTS_MAX = 200, 4000
"""Bounds of :func:`reference_points` (the scene's reference buffer holds the maximum)."""


def reference_points(cfg: RunConfig) -> int:
    """Samples of the drawn reference path: one per 50 ms of the run, 200..4000."""
    return int(np.clip(cfg.sim.duration / 0.05, REFERENCE_POINTS_MIN, REFERENCE_POINTS_MAX))


class SimRunner:
    """Runs the closed loop in a background thread, paced to real time x ``speed``.

    Args:
        cfg: Initial config.
        preset: Name of the preset it came from (shown and exported).
        comparison: Baseline controller for a lock-step comparison run, or None.
        speed: Real-time multiplier (one of :data:`SPEEDS`) or None for as fast as possible.
        playing: Start playing (else paused at t = 0).
        window: Control periods kept for the plots.
        trail: Positions kept for the 3D trail.
        publish_hz: Highest snapshot rate while playing (a step always publishes when paused).
        loop: Replay the scenario from t = 0 when it ends (else pause there).
        compile_first: Compile (or load) the numeric kernels in the simulation thread before
            its first step, with ``Snapshot.compiling`` set meanwhile, so that a caller can
            serve the page at once instead of waiting for numba.
    """

    def __init__(self, cfg: RunConfig, *, preset: str = "", comparison: str | None = None,
                 speed: float | None = 1.0, playing: bool = True, window: int = 300,
                 trail: int = 4000, publish_hz: float = 30.0, loop: bool = False,
                 compile_first: bool = False) -> None:
        self._check_speed(speed)
        self._check_comparison(comparison)
        self._window, self._trail_len = window, trail
        self._publish_period = 1.0 / publish_hz
        self._commands: queue.SimpleQueue[msg.Command] = queue.SimpleQueue()
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._lock = threading.Lock()  # guards _running, _pending, _snapshot, _notices
        self._notices: deque[Notice] = deque(maxlen=50)
        self._pending: RunConfig | None = None
        self._thread: threading.Thread | None = None
        # State below is the simulation thread's (or the constructor's, before start()).
        self._running = cfg
        self._preset = preset
        self._comparison = comparison
        self._speed = speed
        self._playing = playing
        self._loop_on = loop
        self._compiling = compile_first
        self._last_rtf = float("nan")
        self._seq = 0
        self._run_id = 0
        self._cfg_version = 0
        self._halted = ""
        self._rtf_samples: deque[tuple[float, float]] = deque(maxlen=400)
        self._anchor = (time.perf_counter(), 0.0)
        self._last_publish = 0.0
        self.period_hook: Callable[[Any, RunConfig], None] | None = None
        """Called in the simulation thread with each main-run record and its config (the
        dashboard's Record toggle); it must not raise."""
        self._build(cfg)
        self._publish()

    # --- any thread ------------------------------------------------------------------------

    def start(self) -> None:
        """Start the simulation thread."""
        if self._thread is not None:
            raise RuntimeError("runner already started")
        self._thread = threading.Thread(target=self._loop, name="uuv-sim", daemon=True)
        self._thread.start()

    def stop(self, timeout: float = 1.0) -> None:
        """Stop the thread and wait for it (at most ``timeout`` s; one step is milliseconds)."""
        self._stop.set()
        self._wake.set()
        if self._thread is not None:
            self._thread.join(timeout)
            if self._thread.is_alive():
                raise RuntimeError(f"simulation thread did not stop within {timeout} s")

    @property
    def alive(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def snapshot(self) -> Snapshot:
        """The latest published snapshot."""
        with self._lock:
            return self._snapshot

    def latest_config(self) -> RunConfig:
        """The config that will be running after the next step boundary (pending or running)."""
        with self._lock:
            return self._pending if self._pending is not None else self._running

    def propose(self, values: Mapping[str, Any]) -> RunConfig:
        """Accept a change of fields (dotted paths, see ``config.with_values``) for the next step.

        The change is validated against :meth:`latest_config` as a whole before it is
        accepted; an invalid one raises ``ConfigError`` (naming the field) and changes nothing.
        Proposals coalesce: several between two steps are applied together.
        """
        with self._lock:
            base = self._pending if self._pending is not None else self._running
            new = with_values(base, dict(values))  # raises ConfigError: nothing stored
            if new != base:
                self._pending = new
        self._wake.set()
        return new

    def play(self) -> None:
        self._send(msg.Play())

    def pause(self) -> None:
        self._send(msg.Pause())

    def step(self, n: int = 1) -> None:
        """Pause, then advance ``n`` control periods (1..MAX_STEP, so the loop stays responsive)."""
        if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= MAX_STEP:
            raise ValueError(f"n must be an integer in 1..{MAX_STEP}, got {n!r}")
        self._send(msg.Step(n))

    def reset(self) -> None:
        """Back to the config's initial state at t = 0 (the play state is kept)."""
        self._send(msg.Reset())

    def set_speed(self, speed: float | None) -> None:
        """Real-time multiplier from :data:`SPEEDS`, or None for as fast as possible."""
        self._check_speed(speed)
        self._send(msg.Speed(speed))

    def load_config(self, cfg: RunConfig, preset: str = "") -> None:
        """Replace the whole config (a preset or an upload) and restart from t = 0."""
        self._send(msg.Load(cfg, preset))

    def set_loop(self, on: bool) -> None:
        """Replay from t = 0 at the end of the run (True) or pause there (False)."""
        self._send(msg.Loop(bool(on)))

    def set_comparison(self, controller: str | None) -> None:
        """Run ``controller`` (a baseline) beside the main run, or None; restarts both at t = 0."""
        self._check_comparison(controller)
        self._send(msg.Compare(controller))

    def drain_notices(self) -> list[Notice]:
        """Notices since the last call, oldest first."""
        with self._lock:
            out = list(self._notices)
            self._notices.clear()
        return out

    # --- simulation thread -----------------------------------------------------------------

    def _send(self, cmd: msg.Command) -> None:
        self._commands.put(cmd)
        self._wake.set()

    @staticmethod
    def _check_speed(speed: float | None) -> None:
        if speed is not None and speed not in SPEEDS:
            raise ValueError(f"speed must be one of {SPEEDS} or None, got {speed!r}")

    @staticmethod
    def _check_comparison(controller: str | None) -> None:
        if controller is not None and controller not in CONTROLLER_NAMES:
            raise ValueError(f"comparison must be one of {CONTROLLER_NAMES} or None, "
                             f"got {controller!r}")

    def _notify(self, title: str, body: str, level: str = "info") -> None:
        with self._lock:
            self._notices.append(Notice(title, body, level))

    def _build(self, cfg: RunConfig) -> None:
        """New simulations of ``cfg`` at t = 0 (main and comparison); all or nothing."""
        sim = Simulation(cfg)
        ghost = Simulation(cfg, self._comparison) if self._comparison else None
        self._sim, self._ghost = sim, ghost
        n = len(cfg.units)  # the rows are sized for this vehicle's thrusters
        self._history = RunHistory(sim.controller, self._window, self._trail_len, n_thrusters=n)
        self._ghost_history = (RunHistory(ghost.controller, self._window, self._trail_len,
                                          n_thrusters=n) if ghost else None)
        self._after_reset()

    def _after_reset(self) -> None:
        # The MPC counts failures over its lifetime; the dashboard shows them since the reset.
        self._fail0 = (self._sim.failures, self._ghost.failures if self._ghost else 0)
        start = np.asarray(self._running.initial_state.eta)
        self._history.clear(start)
        if self._ghost_history is not None:
            self._ghost_history.clear(start)
        self._halted = ""
        self._run_id += 1
        self._ref_path = self._reference_path(self._running)
        self._reanchor()

    def _reference_path(self, cfg: RunConfig) -> Array:
        path = np.array(self._sim.reference.path(cfg.sim.duration, reference_points(cfg)),
                        dtype=float)
        path.flags.writeable = False
        return path

    def _reset(self) -> None:
        self._sim.reset()
        if self._ghost is not None:
            self._ghost.reset()
        self._after_reset()

    def _apply_pending(self) -> bool:
        """Apply an accepted config change as ``changes.classify`` says (hot or rebuild: in
        place, state and t kept; restart: new runs from t = 0); True if there was one."""
        with self._lock:
            # Both in one step, so latest_config() never shows the old config in between.
            new, self._pending = self._pending, None
            old = self._running
            if new is not None:
                self._running = new
        if new is None:
            return False
        self._cfg_version += 1
        if classify(old, new) is Change.RESTART:
            self._build(new)
            self._notify("Restarted", "That change needs a fresh start: the run is back at t = 0.")
            return True
        self._sim.set_config(new)
        if self._ghost is not None:
            self._ghost.set_config(new)
        if (old.reference != new.reference) or (old.sim.duration != new.sim.duration):
            self._ref_path = self._reference_path(new)
        return True

    def _apply(self, cmd: msg.Command) -> None:
        if isinstance(cmd, msg.Play):
            if self._halted:
                self._notify("Cannot play", self._halted + ". Press Reset first.", "warning")
                return
            if self._sim.done:
                self._reset()
            self._playing = True
            self._reanchor()
        elif isinstance(cmd, msg.Pause):
            self._playing = False
        elif isinstance(cmd, msg.Step):
            self._playing = False
            for _ in range(cmd.n):
                if self._sim.done or self._halted or self._stop.is_set():
                    break
                self._step_once()
        elif isinstance(cmd, msg.Reset):
            self._reset()
        elif isinstance(cmd, msg.Speed):
            self._speed = cmd.speed
            self._reanchor()
        elif isinstance(cmd, msg.Load):
            with self._lock:
                self._pending = None  # edits made against the old config no longer apply
                self._running = cmd.cfg
            self._preset = cmd.preset
            self._cfg_version += 1
            self._build(cmd.cfg)
        elif isinstance(cmd, msg.Loop):
            self._loop_on = cmd.on
        elif isinstance(cmd, msg.Compare):
            self._comparison = cmd.controller
            self._build(self._running)
            if cmd.controller:
                self._notify("Comparison on", f"{cmd.controller} runs beside "
                             f"{self._sim.controller} from the same start: both restarted.")

    def _drain(self, budget_s: float = 0.05) -> bool:
        """Apply the pending config and queued commands; True if anything changed.

        At most ``budget_s`` of commands per call: a flood of them (a script sending Step as fast
        as it can) must not stop the loop from publishing or from noticing stop().
        """
        changed = self._guarded(self._apply_pending)
        end = time.perf_counter() + budget_s
        while time.perf_counter() < end and not self._stop.is_set():
            try:
                cmd = self._commands.get_nowait()
            except queue.Empty:
                return changed
            self._guarded(lambda cmd=cmd: self._apply(cmd))
            # A command may depend on an edit queued just before it (e.g. change, then step).
            self._guarded(self._apply_pending)
            changed = True
        self._wake.set()  # more queued: come back without waiting
        return changed

    def _guarded(self, action: Callable[[], Any]) -> Any:
        """Run ``action``; an unexpected error pauses with a notice rather than kill the thread."""
        try:
            return action()
        except Exception as err:
            traceback.print_exc(file=sys.stderr)
            self._playing = False
            self._notify("Internal error", f"{type(err).__name__}: {err}. Paused.", "error")
            return True

    def _step_once(self) -> None:
        """One control period of every run; pauses with a notice if the main run fails."""
        try:
            rec = self._sim.step()
        except Exception as err:  # a broken step must not kill the thread: pause, keep state
            self._halt(f"main run stopped at t = {self._sim.t:.2f} s: {err}")
            traceback.print_exc(file=sys.stderr)
            return
        self._history.add(rec, self._running, self._sim.failures - self._fail0[0])
        if self.period_hook is not None:
            self.period_hook(rec, self._running)
        if self._sim.divergence:  # the core's one rule, as in every other run
            self._halt(f"{self._sim.divergence} at t = {rec.t:.2f} s")
        self._step_ghost()
        self._rtf_samples.append((time.perf_counter(), self._sim.t))
        if self._sim.done and self._playing and self._loop_on and not self._halted:
            self._last_rtf = self._rtf()
            self._reset()  # replay: the vehicle never sits still while the user tunes
        elif self._sim.done and self._playing:
            self._last_rtf = self._rtf()
            self._playing = False
            self._notify("End of run", f"Reached {self._running.sim.duration:g} s: paused. "
                         "Press Play to run again from the start.")

    def _step_ghost(self) -> None:
        """One period of the comparison run; a failure stops it alone (the main run goes on)."""
        ghost, history = self._ghost, self._ghost_history
        if ghost is None or history is None or history.halted:
            return
        try:
            rec = ghost.step()
            history.add(rec, self._running, ghost.failures - self._fail0[1])
            if ghost.divergence:
                history.halted = f"{ghost.divergence} at t = {rec.t:.2f} s"
        except Exception as err:
            history.halted = str(err)
        if history.halted:
            self._notify("Comparison run stopped", f"{ghost.controller}: {history.halted}",
                         "warning")

    def _halt(self, reason: str) -> None:
        self._halted = reason
        self._history.halted = reason
        self._playing = False
        self._notify("Simulation paused", reason + ". Press Reset to recover.", "error")

    def _reanchor(self) -> None:
        self._anchor = (time.perf_counter(), self._sim.t)
        self._rtf_samples.clear()
        self._rtf_samples.append(self._anchor)

    def _rtf(self) -> float:
        if not self._playing or len(self._rtf_samples) < 2:
            return 0.0
        now = time.perf_counter()
        while len(self._rtf_samples) > 2 and now - self._rtf_samples[0][0] > 2.0:
            self._rtf_samples.popleft()
        (w0, s0), (w1, s1) = self._rtf_samples[0], self._rtf_samples[-1]
        rtf = (s1 - s0) / (w1 - w0) if w1 > w0 else 0.0
        if rtf > 0.0:
            self._last_rtf = rtf
        return rtf

    def _publish(self) -> None:
        self._seq += 1
        snap = Snapshot(
            seq=self._seq, run_id=self._run_id, cfg=self._running, cfg_version=self._cfg_version,
            preset=self._preset, t=self._sim.t, playing=self._playing, done=self._sim.done,
            speed=self._speed, rtf=self._rtf(), last_rtf=self._last_rtf, loop=self._loop_on,
            compiling=self._compiling, main=self._history.view(),
            ghost=self._ghost_history.view() if self._ghost_history is not None else None,
            reference_path=self._ref_path, halted=self._halted,
        )
        with self._lock:
            self._snapshot = snap
        self._last_publish = time.perf_counter()

    def _pace(self) -> None:
        """Wait until wall time catches up with sim time / speed (woken early by commands)."""
        if self._speed is None:
            time.sleep(0)  # let the render thread have the GIL between steps
            return
        w0, s0 = self._anchor
        delay = w0 + (self._sim.t - s0) / self._speed - time.perf_counter()
        if delay > 0:
            self._wake.wait(delay)
        elif delay < -0.25:
            # Falling behind (slow steps or a long GC): drop the debt instead of bursting.
            self._anchor = (time.perf_counter(), self._sim.t)

    def _compile(self) -> None:
        """Compile (or load from numba's cache) every kernel before the first step."""
        from uuv_dash.sim import compile_kernels

        spent = self._guarded(compile_kernels)
        self._compiling = False
        if isinstance(spent, float) and spent > 2.0:
            print(f"compiled the numeric kernels in {spent:.0f} s (cached from now on)",
                  file=sys.stderr)
        self._reanchor()
        self._publish()

    def _loop(self) -> None:
        if self._compiling:
            self._compile()
        else:
            # The clock starts with the thread: time spent between construction and start()
            # is not a debt to step through at once (a run would briefly go faster than asked).
            self._reanchor()
        while not self._stop.is_set():
            self._wake.clear()
            changed = self._drain()
            if self._playing:
                self._step_once()
                if (not self._playing
                        or time.perf_counter() - self._last_publish >= self._publish_period):
                    self._publish()
                self._pace()
            else:
                if changed or self._snapshot.playing:
                    self._publish()
                self._wake.wait(0.1)
