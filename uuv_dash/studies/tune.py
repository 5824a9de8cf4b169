"""``python -m uuv_dash tune PRESET[,PRESET...]``: multi-objective tuning of gains on Optuna.

The driver owns the study (ask-and-tell); the runs go to an engine (``uuv_dash.studies.batch``), a
batch of ``engine.workers`` trials at a time, told back in trial order, so a seeded study is
the same whatever the order in which runs finish. Each trial runs on every preset, and each
objective (minimised) takes the worst preset. The hard requirements are Optuna constraints
(feasible when every value is <= 0), not penalties: no command-limit violation, no divergence,
no solver failure and, unless ``--thrust-limit none``, every |normalised thrust| <= 1.

Search ranges come from the schema (``config.path_meta``): a field marked ``log`` (weights,
gains) spans one decade either side of its schema default on a log scale, within its bounds;
any other field its schema bounds, if they are finite and narrow. ``--range`` narrows either.

For the dashboard and scripts: :func:`run_study` runs in any thread, reports each finished
trial through a callback and stops when an event is set. The study lives in its storage
(SQLite under ``--out`` by default): running the same command again continues it, and trials a
killed driver left running are evaluated again first.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import threading
import warnings
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from uuv_dash import config as cfgmod
from uuv_dash.recording.runs import record_documents
from uuv_dash.studies.batch import Engine, Job, ctrl_c
from uuv_dash.studies.command import (
    EXIT_INTERRUPTED,
    BadInputError,
    Progress,
    add_engine_options,
    bad_input,
    check_engine_options,
    engine_from_args,
    load_base,
)
from uuv_dash.studies.scenarios import parse_sample, preset_scenarios
from uuv_dash.studies.space import parse_range, search_ranges, suggest
from uuv_dash.studies.trials import (
    CONSTRAINTS,
    DEFAULT_OBJECTIVES,
    OBJECTIVE_METRICS,
    TrialResult,
    TuneSpec,
    pareto_front,
    parse_aggregate,
    score,
)
from uuv_dash.studies.tune_outputs import config_name, importances, saved_configs, write_outputs

if TYPE_CHECKING:
    import optuna

DEFAULT_PARAMS = ("mpc.q", "mpc.r", "smc.lam", "smc.k")
SAMPLERS = ("tpe", "nsga2")


# --- the study --------------------------------------------------------------------------------


def make_sampler(spec: TuneSpec) -> optuna.samplers.BaseSampler:
    import optuna

    if spec.sampler == "nsga2":
        return optuna.samplers.NSGAIISampler(seed=spec.seed)
    if spec.sampler == "tpe":
        with warnings.catch_warnings():  # multivariate and constant_liar are "experimental"
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            # constant_liar: the trials of one batch are asked before any is told; it keeps
            # them from all landing on the same point.
            return optuna.samplers.TPESampler(seed=spec.seed, multivariate=True,
                                              constant_liar=True)
    raise BadInputError(f"--sampler: must be one of {', '.join(SAMPLERS)}, got {spec.sampler!r}")


def open_study(spec: TuneSpec) -> optuna.Study:
    """Create the study, or load it from ``spec.storage`` to continue it (BadInputError if the
    stored one tunes something else)."""
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    try:
        study = optuna.create_study(storage=spec.storage, study_name=spec.study_name,
                                    directions=["minimize"] * len(spec.objectives),
                                    sampler=make_sampler(spec), load_if_exists=True)
    except ValueError as err:  # e.g. other directions than the stored study's
        raise BadInputError(f"--study {spec.study_name}: {err}") from None
    stored = study.user_attrs.get("spec")
    if stored is None:
        study.set_user_attr("spec", spec.signature())
        start = _start_values(spec)
        if start is not None:  # today's values first: a reference point, and a warm start
            study.enqueue_trial(start)
    elif stored != json.loads(json.dumps(spec.signature())):
        raise BadInputError(f"--study {spec.study_name}: the stored study tunes other presets, "
                            "parameters, objectives or constraints; give another --study or --out")
    elif spec.seed is not None:
        # A continued study must not replay the random draws of its first session.
        study.sampler = make_sampler(replace(spec, seed=spec.seed + len(study.trials)))
    return study


def _start_values(spec: TuneSpec) -> dict[str, Any] | None:
    """The first preset's values of the tuned fields, if every one is inside its range."""
    cfg = cfgmod.loads(spec.presets[0][1])
    values = {r.field: cfgmod.get_path(cfg, r.field) for r in spec.params}
    inside = all(r.lo <= values[r.field] <= r.hi for r in spec.params)
    return values if inside else None


def trial_configs(spec: TuneSpec, params: dict[str, Any]) -> dict[str, str | None]:
    """Preset name -> the trial's config JSON (None if the schema refuses the values)."""
    out: dict[str, str | None] = {}
    for name, base in spec.runs:
        try:
            out[name] = cfgmod.dumps(cfgmod.with_values(cfgmod.loads(base), params))
        except cfgmod.ConfigError:
            out[name] = None
    return out


def _suggest(trial: optuna.Trial, spec: TuneSpec) -> dict[str, Any]:
    # Every field is asked for, also on a trial resumed from storage: Optuna returns a value
    # already stored and samples only the rest, so a driver killed between two suggestions
    # leaves a trial that resumes with all of its fields.
    return {r.field: suggest(trial, r) for r in spec.params}


def _finish(study: optuna.Study, trial: optuna.Trial, spec: TuneSpec, params: dict[str, Any],
            configs: dict[str, str | None], results: dict[str, dict[str, Any]]) -> TrialResult:
    metrics = {p: results[p]["metrics"] if p in results else None for p in configs}
    statuses = {p: results[p]["status"] if p in results else "error" for p in configs}
    values, nominal, cons = score(spec, metrics)
    # Optuna 5's way (constraints_func is deprecated): the samplers and best_trials read them.
    for name, value in zip(CONSTRAINTS, cons, strict=False):
        trial.set_constraint(name, value)
    trial.set_user_attr("statuses", statuses)
    trial.set_user_attr("metrics", metrics)
    trial.set_user_attr("nominal", list(nominal))
    study.tell(trial, list(values))
    return TrialResult(trial.number, params, values, cons, all(c <= 0 for c in cons),
                       {p: c for p, c in configs.items() if c is not None}, metrics, statuses,
                       nominal)


def run_study(spec: TuneSpec, engine: Engine, trials: int,
              on_trial: Callable[[TrialResult], None] | None = None,
              stop: threading.Event | None = None,
              study: optuna.Study | None = None) -> list[TrialResult]:
    """Run ``trials`` new trials (after re-running those a killed driver left running).

    Safe in a background thread. ``on_trial`` is called in this thread for each finished trial,
    in trial order. Setting ``stop`` ends the study at the next finished run: trials not
    finished are told as failed. Returns the finished trials of this call.
    """
    import optuna

    study = study or open_study(spec)
    stop = stop or threading.Event()
    state = optuna.trial.TrialState
    existing = study.get_trials(deepcopy=False)
    resumed = [optuna.Trial(study, ft._trial_id) for ft in existing if ft.state == state.RUNNING]
    # Trials numbered from here are this call's: the next new one, or a queued (WAITING) one that
    # ask() will start (the preset's values are queued when the study is created).
    first_new = min([ft.number for ft in existing if ft.state == state.WAITING] + [len(existing)])
    finished: list[TrialResult] = []
    new = 0
    batch: list[optuna.Trial] = []
    try:
        while not stop.is_set() and (resumed or new < trials):
            batch = resumed[: engine.workers]
            resumed = resumed[len(batch):]
            while len(batch) < engine.workers and new < trials and not resumed:
                batch.append(study.ask())
                new += 1
            done = _run_batch(spec, engine, study, batch, stop)
            if done is None:  # stopped mid-batch
                break
            batch = []
            finished.extend(done)
            for result in done:
                if on_trial is not None:
                    on_trial(result)
    finally:
        # A batch that did not finish (stop, Ctrl-C, an error) is failed, not left running:
        # only a killed driver leaves trials to resume. So is a trial that a Ctrl-C inside
        # study.ask() (stored, its sampler still running) left in no batch: every trial this
        # call numbered. Like resuming, this assumes one driver per study.
        ours = {t.number for t in batch}
        _fail_running(spec, study, lambda n: n in ours or n >= first_new)
    return finished


def _fail_running(spec: TuneSpec, study: optuna.Study, ours: Callable[[int], bool]) -> None:
    """Tell every RUNNING trial whose number ``ours`` accepts as failed.

    An interrupt that lands inside a storage write can leave the study's connection unusable,
    or SQLite's file locked for a while: a trial that cannot be told is retried through a new
    connection to the storage, and one that still cannot be told is named on stderr (a later
    run of the study runs it again).
    """
    import optuna

    fail = optuna.trial.TrialState.FAIL
    running = [ft.number for ft in study.get_trials(
        deepcopy=False, states=(optuna.trial.TrialState.RUNNING,)) if ours(ft.number)]
    errors: list[str] = []

    def tell_all(target: optuna.Study, numbers: list[int]) -> list[int]:
        left = []
        for number in numbers:
            try:
                target.tell(number, state=fail, skip_if_finished=True)
            except Exception as err:  # retried below, then reported
                cause = err.__cause__ or err
                errors.append(f"{type(cause).__name__}: {cause}")
                left.append(number)
        return left

    left = tell_all(study, running)
    if left and spec.storage:
        try:
            left = tell_all(optuna.load_study(study_name=spec.study_name, storage=spec.storage),
                            left)
        except Exception as err:  # reported below
            errors.append(f"{type(err).__name__}: {err}")
    if left:
        print(f"warning: could not mark trial(s) {', '.join(map(str, left))} as failed "
              f"({errors[-1] if errors else 'no storage to reconnect to'}); a later run of "
              "this study runs them again", file=sys.stderr)


def _run_batch(spec: TuneSpec, engine: Engine, study: optuna.Study, batch: list[optuna.Trial],
               stop: threading.Event) -> list[TrialResult] | None:
    """Evaluate and tell one batch of trials; None (nothing told) if ``stop`` was set first."""
    asked = [(t, p, trial_configs(spec, p)) for t in batch for p in [_suggest(t, spec)]]
    jobs, owner = [], []
    for n, (_, _, configs) in enumerate(asked):
        for name, js in configs.items():
            if js is not None:
                jobs.append(Job(js, spec.controller))
                owner.append((n, name))
    results: list[dict[str, dict[str, Any]]] = [{} for _ in asked]
    received = 0
    it = engine.imap(jobs)
    try:
        for i, res in it:
            n, name = owner[i]
            results[n][name] = res
            received += 1
            if stop.is_set():
                break
    finally:
        it.close()
    if received < len(jobs):
        return None
    return [_finish(study, t, spec, p, configs, results[n])
            for n, (t, p, configs) in enumerate(asked)]


def result_of(spec: TuneSpec, ft: optuna.trial.FrozenTrial) -> TrialResult:
    """A stored complete trial as a TrialResult (its configs rebuilt from its parameters)."""
    configs = trial_configs(spec, ft.params)
    stored = ft.constraints
    cons = tuple(stored[name] for name in CONSTRAINTS if name in stored)
    return TrialResult(ft.number, dict(ft.params), tuple(ft.values), cons,
                       bool(cons) and all(c <= 0 for c in cons),
                       {p: c for p, c in configs.items() if c is not None},
                       ft.user_attrs.get("metrics", {}), ft.user_attrs.get("statuses", {}),
                       tuple(ft.user_attrs.get("nominal", ft.values)))


def study_results(spec: TuneSpec, study: optuna.Study) -> list[TrialResult]:
    """Every complete trial of the study (this run's and earlier ones) that has all the tuned
    fields. One without (an earlier version could resume a half-suggested trial; it ran with
    the preset's values for the rest) is left out: its parameters do not say what ran."""
    import optuna

    names = {r.field for r in spec.params}
    return [result_of(spec, ft) for ft in study.get_trials(
        deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,)) if names <= set(ft.params)]


# --- outputs ----------------------------------------------------------------------------------


def baseline(spec: TuneSpec, engine: Engine) -> dict[str, Any]:
    """The presets as given (today's defaults), on the scenarios too: objectives (aggregated
    and nominal), constraints and metrics."""
    jobs = [Job(js, spec.controller) for _, js in spec.runs]
    res = dict(engine.imap(jobs))
    metrics = {name: res[i]["metrics"] for i, (name, _) in enumerate(spec.runs)}
    values, nominal, cons = score(spec, metrics)
    return {"values": list(values), "nominal": list(nominal), "constraints": list(cons),
            "feasible": all(c <= 0 for c in cons), "metrics": metrics}


# --- command line -----------------------------------------------------------------------------


def add_parser(sub: Any) -> None:
    """Register ``tune`` on the CLI's subparsers."""
    tp = sub.add_parser("tune", help="multi-objective tuning of gains on one or more presets",
                        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    tp.add_argument("presets", help="comma-separated config files or preset names")
    tp.add_argument("--params", default=",".join(DEFAULT_PARAMS), metavar="FIELD,...",
                    help="fields to tune, vectors per element (default "
                         f"{','.join(DEFAULT_PARAMS)})")
    tp.add_argument("--range", action="append", default=[], metavar="FIELD=LO:HI[:log]",
                    help="narrow a parameter's search range (repeatable)")
    tp.add_argument("--objectives", default=",".join(DEFAULT_OBJECTIVES), metavar="METRIC,...",
                    help=f"metrics to minimise, each over the worst preset (default "
                         f"{','.join(DEFAULT_OBJECTIVES)}; vectors by their largest |element|)")
    tp.add_argument("--scenarios", type=int, default=0, metavar="K",
                    help="also score every trial on K perturbed copies of each preset, drawn "
                         "once for the study (the same K for every trial)")
    tp.add_argument("--sample", action="append", default=[], metavar="FIELD=LO:HI[:log]",
                    help="what a scenario perturbs, as robust --sample (repeatable)")
    tp.add_argument("--current", type=float, metavar="SPEED",
                    help="a scenario current of this speed (m/s) in a drawn direction")
    tp.add_argument("--aggregate", default="worst", metavar="worst|mean|cvar:ALPHA",
                    help="an objective over the presets and scenarios (default worst)")
    tp.add_argument("--thrust-limit", default="1", metavar="X|none",
                    help="constraint max |normalised thrust| <= X (default 1; none drops it)")
    tp.add_argument("--trials", type=int, default=50, help="new trials to run (default 50)")
    tp.add_argument("--seed", type=int, default=0, help="sampler seed (default 0)")
    tp.add_argument("--sampler", choices=SAMPLERS, default="tpe",
                    help="tpe (default: sample-efficient at small budgets) or nsga2")
    tp.add_argument("--controller", choices=cfgmod.CONTROLLER_NAMES, help="override the controller")
    tp.add_argument("--set", action="append", default=[], metavar="SECTION.FIELD=JSON",
                    help="override one field of every preset (repeatable)")
    add_engine_options(tp)
    tp.add_argument("--out", default="tune-out", help="output folder (default tune-out)")
    tp.add_argument("--record", action="store_true",
                    help="also record each saved config's run (trial-N-PRESET.mcap)")
    tp.add_argument("--storage", metavar="URL",
                    help="Optuna storage (default sqlite:///OUT/study.db)")
    tp.add_argument("--study", default="tune", metavar="NAME", help="study name (default tune)")
    tp.set_defaults(func=cmd_tune)


def spec_from_args(args: argparse.Namespace) -> TuneSpec:
    """The TuneSpec of the command line; BadInputError naming the field on bad input."""
    check_engine_options(args)
    if args.trials < 1:
        raise BadInputError(f"--trials: must be >= 1, got {args.trials}")
    presets = []
    for name in [p for p in args.presets.split(",") if p.strip()]:
        label, cfg = load_base(name.strip(), args.set, args.controller)
        presets.append((label, cfgmod.dumps(cfg)))
    if not presets:
        raise BadInputError("no preset given")
    params = [p.strip() for p in args.params.split(",") if p.strip()]
    if not params:
        raise BadInputError("--params: no field given")
    narrowed = [r for text in args.range for r in parse_range(text, "--range")]
    objectives = tuple(o.strip() for o in args.objectives.split(",") if o.strip())
    for o in objectives:
        if o not in OBJECTIVE_METRICS:
            raise BadInputError(f"--objectives {o}: unknown metric (known: "
                           f"{', '.join(OBJECTIVE_METRICS)})")
    if not objectives:
        raise BadInputError("--objectives: no metric given")
    limit = None if args.thrust_limit.lower() == "none" else _positive(args.thrust_limit)
    out = Path(args.out)
    storage = args.storage or f"sqlite:///{(out / 'study.db').resolve()}"
    try:
        how = parse_aggregate(args.aggregate)
    except ValueError as err:
        raise BadInputError(str(err)) from None
    ranges = tuple(search_ranges(params, narrowed))
    scenarios: tuple[tuple[str, str], ...] = ()
    if args.scenarios or args.sample or args.current is not None:
        sample = [r for text in args.sample for r in parse_sample(text)]
        scenarios = preset_scenarios(presets, sample, args.scenarios, args.seed, args.current,
                                     [r.field for r in ranges])
    spec = TuneSpec(tuple(presets), ranges, objectives, args.controller, args.sampler,
                    args.seed, limit, storage, args.study, scenarios, how)
    for r in spec.params:  # both ends of every range must be valid configs
        for end in (r.lo, r.hi):
            value = int(end) if r.integer else end
            if None in trial_configs(spec, {r.field: value}).values():
                raise BadInputError(f"--range {r.field}: the schema refuses {value:g}")
    return spec


def _positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise BadInputError(f"--thrust-limit: expected a number or none, got {text!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise BadInputError(f"--thrust-limit: must be > 0, got {text!r}")
    return value


def describe(spec: TuneSpec, values: Sequence[float]) -> str:
    return ", ".join(f"{o} {v:.4g}" for o, v in zip(spec.objectives, values, strict=True))


def cmd_tune(args: argparse.Namespace) -> int:
    try:
        spec = spec_from_args(args)
        out = Path(args.out)
        if spec.storage and spec.storage.startswith("sqlite:///"):
            out.mkdir(parents=True, exist_ok=True)
        study = open_study(spec)
    except BadInputError as err:
        return bad_input(err)
    interrupted = False
    base: dict[str, Any] | None = None
    resumed = sum(t.state.name == "RUNNING" for t in study.get_trials(deepcopy=False))
    with engine_from_args(args) as engine, \
            Progress(args.trials + resumed, f"tune {spec.study_name}") as bar, \
            ctrl_c(graceful=True) as stop:
        try:
            base = baseline(spec, engine)
            # stop: the first Ctrl-C ends the study at the next finished run, its unfinished
            # trials failed; an interrupt raised anywhere could land inside a storage write and
            # leave SQLite's file locked against the clean-up (a second Ctrl-C still does)
            run_study(spec, engine, args.trials, on_trial=lambda _: bar.advance(), stop=stop,
                      study=study)
        except KeyboardInterrupt:
            interrupted = True
        interrupted = interrupted or stop.is_set()
    results = study_results(spec, study)
    front = pareto_front(results)
    write_outputs(out, spec, results, front, base, importances(spec, study))
    if args.record:  # a recording beside each saved config (docs/recording.md)
        record_documents((out / config_name(r.number, p).replace(".json", ".mcap"), js, None)
                         for r in front for p, js in saved_configs(spec, r).items())
    print(f"tune {spec.study_name}: {len(results)} complete trials in the study, "
          f"{len(front)} on the Pareto front" + (" (interrupted)" if interrupted else "")
          + (f"; objectives: {spec.aggregate} of {len(spec.presets)} preset(s) and "
             f"{len(spec.scenarios)} scenario(s)" if spec.scenarios else ""))
    if base is not None:
        print(f"  defaults   : {describe(spec, base['values'])}"
              + ("" if base["feasible"] else " (infeasible)"))
    for r in front:
        files = ", ".join(str(out / config_name(r.number, p)) for p in saved_configs(spec, r))
        print(f"  trial {r.number:>4}: {describe(spec, r.values)}; {files}")
    return EXIT_INTERRUPTED if interrupted else 0
