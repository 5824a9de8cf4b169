"""The dashboard's tuning job: one at a time, shared by every browser, run in the background.

:class:`TuningJob` owns the lifecycle (start, progress with an ETA, stop, the refusal of a second
start while one runs); the search itself is an injected :data:`Tuner` callable, so the job is
tested with a stand-in and driven by ``studies.tune`` in the app. The tuner runs in the job's
own thread and reports each finished trial through a callback; the live simulation thread is
never involved. Readers (the render loop, any browser) take an immutable :class:`JobState`.
"""

from __future__ import annotations

import sys
import threading
import time
import traceback
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from uuv_dash.config import RunConfig

Array = np.ndarray

IDLE, RUNNING, STOPPING, FINISHED, STOPPED, FAILED = (
    "idle", "running", "stopping", "finished", "stopped", "failed")


@dataclass(frozen=True)
class TuneRequest:
    """What the user asked for in the ``Tune`` folder."""

    base: RunConfig
    """The live config when tuning started: every trial changes only the tuned groups of it."""
    groups: tuple[str, ...]
    """Parameter groups to tune (e.g. "MPC weights", "horizons", "SMC gains")."""
    trials: int
    workers: int
    objectives: tuple[str, ...]
    """Objective names, all minimised, in the order of :attr:`Trial.values`."""
    scenarios: int = 0
    """Robust tuning: each trial also runs on this many perturbed copies of the base config,
    drawn once for the job (0: the nominal config only)."""
    aggregate: str = "worst"
    """How an objective is taken over the nominal run and the scenarios (``studies.trials``)."""
    perturbation: str = ""
    """What a scenario perturbs (``studies.scenarios.parse_perturbation``)."""

    def __post_init__(self) -> None:
        if not self.groups:
            raise ValueError("groups: choose at least one parameter group to tune")
        if not self.objectives:
            raise ValueError("objectives: choose at least one objective")
        if self.trials < 1:
            raise ValueError(f"trials: must be >= 1, got {self.trials}")
        if self.workers < 1:
            raise ValueError(f"workers: must be >= 1, got {self.workers}")
        if self.scenarios < 0:
            raise ValueError(f"scenarios: must be >= 0, got {self.scenarios}")
        if self.scenarios:
            from uuv_dash.studies.scenarios import parse_perturbation
            from uuv_dash.studies.trials import parse_aggregate

            parse_aggregate(self.aggregate)  # ValueError naming --aggregate
            parse_perturbation(self.perturbation)  # BadInputError (a ValueError) naming it


@dataclass(frozen=True)
class Trial:
    """One finished trial."""

    number: int
    cfg: RunConfig
    values: tuple[float, ...]
    """Objective values in :attr:`TuneRequest.objectives` order (minimised)."""
    feasible: bool
    """Met every constraint (no limit violation, no divergence, ...); infeasible trials are
    drawn grey and never on the Pareto front."""


Tuner = Callable[[TuneRequest, Callable[[Trial], None], threading.Event], None]
"""``tuner(request, on_trial, stop)``: run ``request.trials`` trials, call ``on_trial`` as each
finishes (from any thread) and return early once ``stop`` is set."""


@dataclass(frozen=True)
class JobState:
    """A tuning job as published to readers; never mutated."""

    job: int
    """Increases with every accepted start (0: never started)."""
    state: str
    """``idle``, ``running``, ``stopping``, ``finished``, ``stopped`` or ``failed``."""
    request: TuneRequest | None = None
    trials: tuple[Trial, ...] = ()
    started: float = 0.0
    """time.monotonic() of the start."""
    ended: float = 0.0
    """time.monotonic() of the end (0 while running)."""
    message: str = ""
    """The failure, or how the job ended."""
    front: tuple[int, ...] = field(default=())
    """Indices into :attr:`trials` of the Pareto-optimal feasible trials."""

    @property
    def active(self) -> bool:
        return self.state in (RUNNING, STOPPING)

    @property
    def total(self) -> int:
        return self.request.trials if self.request is not None else 0

    def eta_s(self, now: float | None = None) -> float | None:
        """Seconds until the last trial, from the mean pace so far (None before the first)."""
        if not self.active or not self.trials:
            return None
        now = time.monotonic() if now is None else now
        per_trial = (now - self.started) / len(self.trials)
        return per_trial * max(0, self.total - len(self.trials))

    def progress(self, now: float | None = None) -> str:
        """One line for the status, e.g. "tuning: 3 / 6 trials, ETA 4 s"."""
        if self.state == IDLE:
            return "tuning: not started"
        done = f"{len(self.trials)} / {self.total} trials"
        if self.active:
            eta = self.eta_s(now)
            return f"tuning: {done}, ETA " + ("–" if eta is None else f"{eta:.0f} s") + (
                " (stopping)" if self.state == STOPPING else "")
        return f"tuning {self.state}: {done}" + (f" ({self.message})" if self.message else "")


def front_indices(trials: Sequence[Trial]) -> tuple[int, ...]:
    """Indices of the Pareto-optimal feasible trials (``studies.trials.pareto_front``: no other
    feasible trial is as good in every objective and better in one), in trial order."""
    from uuv_dash.studies.trials import pareto_front

    on_front = {id(t) for t in pareto_front(trials)}
    return tuple(i for i, t in enumerate(trials) if id(t) in on_front)


class TuningJob:
    """At most one tuning job at a time, started and stopped from any thread.

    Args:
        tuner: The search (see :data:`Tuner`).
    """

    def __init__(self, tuner: Tuner) -> None:
        self._tuner = tuner
        self._lock = threading.Lock()
        self._state = JobState(0, IDLE)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def state(self) -> JobState:
        with self._lock:
            return self._state

    def start(self, request: TuneRequest) -> str:
        """Start tuning; returns "" if it started, else the reason it was refused."""
        with self._lock:
            current = self._state
            if current.active:
                return (f"a tuning job is already running ({len(current.trials)} / "
                        f"{current.total} trials done): stop it first")
            self._stop = threading.Event()
            job = current.job + 1
            self._state = JobState(job, RUNNING, request, started=time.monotonic())
            self._thread = threading.Thread(target=self._run, args=(job, request, self._stop),
                                            name="uuv-tune", daemon=True)
            self._thread.start()
        return ""

    def stop(self) -> bool:
        """Ask the running job to stop (it ends after the trials in flight); False if none."""
        with self._lock:
            if self._state.state != RUNNING:
                return False
            self._stop.set()
            self._state = replace(self._state, state=STOPPING)
            return True

    def join(self, timeout: float | None = None) -> None:
        """Wait for the job's thread (tests, shutdown)."""
        thread = self._thread
        if thread is not None:
            thread.join(timeout)

    # --- the job's thread ------------------------------------------------------------------------

    def _on_trial(self, job: int, trial: Trial) -> None:
        with self._lock:
            st = self._state
            if st.job != job or not st.active or len(st.trials) >= st.total:
                return  # a late report of a job that ended, or more trials than asked
            trials = (*st.trials, trial)
            self._state = replace(st, trials=trials, front=front_indices(trials))

    def _run(self, job: int, request: TuneRequest, stop: threading.Event) -> None:
        state, message = FINISHED, ""
        try:
            self._tuner(request, lambda trial: self._on_trial(job, trial), stop)
            if stop.is_set():
                state = STOPPED
        except Exception as err:  # the dashboard keeps running; the status says why
            traceback.print_exc(file=sys.stderr)
            state, message = FAILED, f"{type(err).__name__}: {err}"
        with self._lock:
            if self._state.job == job:
                self._state = replace(self._state, state=state, message=message,
                                       ended=time.monotonic())


# --- the real search: uuv_dash.studies.tune on the local process pool ----------------------------

OBJECTIVES = {"RMS error after 5 s": "rms_position_error_after_5s_m",
              "peak thrust": "peak_thrust_norm",
              "final error": "final_position_error_m",
              "max speed jump": "max_abs_dnu_cmd"}
"""Objective label -> the metric ``studies.trials.objective`` minimises."""
DEFAULT_OBJECTIVES = ("RMS error after 5 s", "peak thrust")


def optuna_tuner(request: TuneRequest, on_trial: Callable[[Trial], None],
                 stop: threading.Event, preset: str = "live") -> None:
    """:data:`Tuner` on ``uuv_dash.studies.tune``: a seeded multi-objective Optuna study of the
    request's groups around its base config, ``request.workers`` runs at a time on the local
    process pool (``uuv_dash.studies.batch``); the first trial is the base config itself."""
    from uuv_dash import config as cfgmod
    from uuv_dash.studies.batch import make_engine
    from uuv_dash.studies.scenarios import parse_perturbation, preset_scenarios
    from uuv_dash.studies.space import group_ranges
    from uuv_dash.studies.trials import TuneSpec
    from uuv_dash.studies.tune import run_study

    presets = ((preset, cfgmod.dumps(request.base)),)
    params = tuple(group_ranges(request.base, request.groups))
    scenarios: tuple[tuple[str, str], ...] = ()
    if request.scenarios:
        ranges, current = parse_perturbation(request.perturbation)
        scenarios = preset_scenarios(presets, ranges, request.scenarios, 0, current,
                                     [r.field for r in params])
    spec = TuneSpec(presets=presets, params=params,
                    objectives=tuple(OBJECTIVES[o] for o in request.objectives),
                    scenarios=scenarios, aggregate=request.aggregate)

    def told(result: Any) -> None:
        text = result.configs.get(preset)
        cfg = cfgmod.loads(text) if text is not None else request.base
        on_trial(Trial(result.number, cfg, tuple(result.values), bool(result.feasible)))

    with make_engine("local", request.workers) as engine:
        run_study(spec, engine, request.trials, on_trial=told, stop=stop)


def importance_markdown(request: TuneRequest, trials: Sequence[Trial], top: int = 3) -> str:
    """Which tuned parameters matter for each objective so far (``studies.tune_outputs``'s
    PED-ANOVA), the ``top`` of each, as a line of the Tune folder; ``""`` while too few."""
    from uuv_dash import config as cfgmod
    from uuv_dash.studies.space import group_ranges
    from uuv_dash.studies.tune_outputs import MIN_TRIALS_FOR_IMPORTANCE, importances_of

    if len(trials) < MIN_TRIALS_FOR_IMPORTANCE:
        return ""
    params = group_ranges(request.base, request.groups)
    points = [({r.field: float(cfgmod.get_path(t.cfg, r.field)) for r in params}, t.values)
              for t in trials]
    imp = importances_of(params, request.objectives, points)
    if not imp:
        return ""
    parts = [f"{o}: " + ", ".join(f"{k} {v:.2f}" for k, v in sorted(
        d.items(), key=lambda kv: -kv[1])[:top]) for o, d in imp.items()]
    return "**Which parameters matter** (PED-ANOVA)  \n" + "  \n".join(parts)


def objective_functions() -> dict[str, Callable[[Mapping[str, Any]], float]]:
    """Objective label -> its value for one run's metrics (the Pareto plot's markers)."""
    from uuv_dash.studies.trials import objective

    return {label: (lambda m, name=name: objective(name, dict(m)))
            for label, name in OBJECTIVES.items()}
