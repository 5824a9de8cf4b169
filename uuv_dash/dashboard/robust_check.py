"""The dashboard's robustness check of the live config: its success rate over perturbed plants.

One check at a time, shared by every browser, in a thread of its own on the local process pool
(``studies.robust``: the scenarios, the verdict, the Wilson interval); the simulation thread is
never involved. Readers take an immutable :class:`CheckState`; the worst failed scenario is a
config the ``Load worst case`` button runs live.
"""

from __future__ import annotations

import sys
import threading
import traceback
from dataclasses import dataclass, replace
from typing import Any

from uuv_dash import config as cfgmod
from uuv_dash.config import RunConfig

IDLE, RUNNING, STOPPING, FINISHED, STOPPED, FAILED = (
    "idle", "running", "stopping", "finished", "stopped", "failed")


@dataclass(frozen=True)
class CheckState:
    """What a check has found so far."""

    state: str = IDLE
    job: int = 0
    done: int = 0
    total: int = 0
    successes: int = 0
    message: str = ""
    worst: RunConfig | None = None
    """The worst failed scenario's config (None until a check ends with a failure)."""
    worst_reasons: tuple[str, ...] = ()
    interval: tuple[float, float] | None = None

    @property
    def active(self) -> bool:
        return self.state in (RUNNING, STOPPING)

    def markdown(self) -> str:
        """The check's line in the Tune folder."""
        if self.state == IDLE:
            return "Robustness: not checked"
        if self.state == FAILED:
            return f"Robustness check failed: {self.message}"
        if self.done == 0:
            return f"Robustness: {self.state}, 0 of {self.total} runs"
        from uuv_dash.studies.robust import wilson

        lo, hi = self.interval or wilson(self.successes, self.done)
        text = (f"Robustness: **{self.successes}/{self.done}** succeeded, "
                f"{100 * self.successes / self.done:.1f} % (95 % interval {100 * lo:.1f}-"
                f"{100 * hi:.1f} %)" + (f"; {self.state}" if self.state != FINISHED else ""))
        if self.done < self.total and self.state != STOPPED:
            text += f", {self.done} of {self.total} runs"
        if self.worst_reasons:
            text += f"  \nworst case: {'; '.join(self.worst_reasons)}"
        return text


class RobustCheck:
    """Start, follow and stop the robustness check (any thread)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._state = CheckState()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def state(self) -> CheckState:
        with self._lock:
            return self._state

    def start(self, cfg: RunConfig, perturbation: str, samples: int, workers: int) -> str:
        """Start a check of ``cfg``; the reason it is refused, or ``""``. Bad input (the
        perturbation, a count) is refused naming it before anything runs."""
        from uuv_dash.studies.command import BadInputError
        from uuv_dash.studies.scenarios import draw, parse_perturbation

        with self._lock:
            if self._state.active:
                return "a robustness check is running; stop it first"
        if workers < 1:
            return f"workers: must be >= 1, got {workers}"
        try:
            ranges, current = parse_perturbation(perturbation)
            scenarios = draw(cfg, ranges, samples, 0, current=current)
        except BadInputError as err:
            return str(err)
        stop = threading.Event()
        with self._lock:
            job = self._state.job + 1
            self._state = CheckState(RUNNING, job, 0, len(scenarios))
            self._stop = stop
        self._thread = threading.Thread(target=self._run, args=(job, scenarios, workers, stop),
                                        name="robust-check", daemon=True)
        self._thread.start()
        return ""

    def stop(self) -> bool:
        with self._lock:
            if not self._state.active:
                return False
            self._state = replace(self._state, state=STOPPING)
        self._stop.set()
        return True

    def join(self, timeout: float | None = None) -> None:
        if self._thread is not None:
            self._thread.join(timeout)

    def _update(self, job: int, **changes: Any) -> None:
        with self._lock:
            if self._state.job == job:
                self._state = replace(self._state, **changes)

    def _run(self, job: int, scenarios: list[Any], workers: int, stop: threading.Event) -> None:
        from uuv_dash.studies.batch import make_engine
        from uuv_dash.studies.robust import Criteria, run_scenarios, summary

        rows: list[dict[str, Any]] = []
        try:
            with make_engine("local", workers) as engine:
                it = run_scenarios(scenarios, engine, Criteria())
                try:
                    for row in it:
                        rows.append(row)
                        self._update(job, done=len(rows),
                                     successes=sum(r["success"] for r in rows))
                        if stop.is_set():
                            break
                finally:
                    it.close()
        except Exception as err:  # the dashboard keeps running; the line says why
            traceback.print_exc(file=sys.stderr)
            self._update(job, state=FAILED, message=f"{type(err).__name__}: {err}")
            return
        if not rows:
            self._update(job, state=STOPPED)
            return
        info = summary(rows, Criteria(), worst=1)
        worst = None
        reasons: tuple[str, ...] = ()
        if info["worst"]:
            i = info["worst"][0]
            worst = cfgmod.loads(scenarios[i].config_json)
            reasons = tuple(next(r["reasons"] for r in rows if r["run"] == i))
        self._update(job, state=STOPPED if stop.is_set() else FINISHED,
                     interval=tuple(info["wilson_95"]), worst=worst, worst_reasons=reasons)
