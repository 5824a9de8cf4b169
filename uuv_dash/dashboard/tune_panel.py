"""Tuning in the page: the whole-run preview, the pinned baseline, the ``Tune`` folder and the
``Constraint activity`` plot. Built once on the shared GUI; :meth:`TuneUi.tick` runs in the
render loop.

Who does what (the rules of ``panels.py`` hold here too):

* Callbacks (viser's pool) only record a wish (pin the baseline) or call something that is
  safe from any thread and never touches the simulation: the tuning job's start/stop, the
  runner's command queue (``load_config``), a file download to the clicking browser.
* :meth:`TuneUi.tick` (the render thread) submits every accepted config to the preview worker,
  and draws what changed: the metrics table, the preview and baseline traces over the live
  plots and in the 3D scene, the Pareto plot, the dropdown of Pareto configs, the activity
  heatmap. Nothing here runs on the simulation thread, and nothing writes an input widget
  from it.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
import viser

from uuv_dash.config import DOF_NAMES, RunConfig
from uuv_dash.dashboard import files
from uuv_dash.dashboard.history import RunView
from uuv_dash.dashboard.panels import notify
from uuv_dash.dashboard.plots import ERROR_NAMES, THRUSTERS, decimate
from uuv_dash.dashboard.preview import BaselineStore, Preview, PreviewWorker, metrics_markdown
from uuv_dash.dashboard.robust_check import CheckState, RobustCheck
from uuv_dash.dashboard.runner import SimRunner, Snapshot
from uuv_dash.dashboard.scene import polyline_segments, to_display
from uuv_dash.dashboard.stream import LivePlot
from uuv_dash.dashboard.tune_plots import (
    activity_data,
    new_activity,
    new_pareto,
    pareto_data,
)
from uuv_dash.dashboard.tuning import (
    JobState,
    Tuner,
    TuneRequest,
    TuningJob,
    importance_markdown,
)
from uuv_dash.studies.scenarios import DEFAULT_PERTURBATION

PREVIEW_COLOR = "#ff7f0e"
BASELINE_COLOR = "#9e9e9e"
PATH_POINTS = 4000
"""Segments of a previewed path in the 3D scene (a longer run is thinned to this)."""
NO_TRIALS = "(no trials yet)"
AGGREGATES = ("worst", "mean", "cvar:0.2")
"""The Tune folder's choices of how a robust trial's scenarios are taken together."""

Objective = Callable[[Mapping[str, Any]], float]
"""An objective (minimised) of a run's metrics (``uuv_dash.metrics.metrics``)."""

OVERLAYS: dict[str, tuple[tuple[str, Callable[[RunView], np.ndarray]], ...]] = {
    "thrust": tuple((name, lambda v, i=i: v.thrust[:, i]) for i, name in enumerate(THRUSTERS)),
    "velocity": tuple((dof, lambda v, i=i: v.nu[:, i]) for i, dof in enumerate(DOF_NAMES)),
    "jump": tuple((f"{dof} jump", lambda v, i=i: v.dnu_cmd[:, i])
                  for i, dof in enumerate(DOF_NAMES)),
    "error": tuple((name, lambda v, i=i: v.error[:, i]) for i, name in enumerate(ERROR_NAMES)),
}
"""Plot key -> (live trace it shadows, the signal of a run): what the preview (dashed) and the
baseline (grey) draw over each live plot."""
_EMPTY = {"x": np.zeros(0, np.float32), "y": np.zeros(0, np.float32), "visible": False}


def _thin(points: np.ndarray, n: int) -> np.ndarray:
    if len(points) <= n:
        return points
    return points[np.linspace(0, len(points) - 1, n).round().astype(int)]


class TuneUi:
    """Preview, baseline, tuning and constraint activity for one dashboard.

    Args:
        server: The viser server (its shared GUI and scene).
        runner: The simulation runner (configs are read from it and loaded into it).
        tuner: The search the ``Tune`` folder starts (see :data:`~.tuning.Tuner`).
        groups: Parameter groups offered, name -> tuned by default.
        objectives: Objective name -> function of a run's metrics, in the order offered; the
            first two (of those chosen) are the Pareto plot's axes.
        default_objectives: Names checked at first.
        worker: The preview worker (default: a new one).
    """

    def __init__(self, server: viser.ViserServer, runner: SimRunner, tuner: Tuner,
                 groups: Mapping[str, bool], objectives: Mapping[str, Objective],
                 default_objectives: Sequence[str], worker: PreviewWorker | None = None
                 ) -> None:
        self.server, self.runner = server, runner
        self.preview = worker or PreviewWorker()
        self.baseline = BaselineStore()
        self.job = TuningJob(tuner)
        self.check = RobustCheck()
        self._drawn_check: CheckState | None = None
        self._importance_of: tuple[int, int] = (0, 0)
        self.groups, self.objectives = dict(groups), dict(objectives)
        self.default_objectives = tuple(default_objectives)
        self._lock = threading.Lock()
        self._pin_wanted: RunConfig | None = None
        self._pin_client: viser.ClientHandle | None = None
        self._submitted: RunConfig | None = None
        self._drawn: tuple[Any, ...] = ()
        self._drawn_job: tuple[Any, ...] = ()
        self._drawn_seq = -1
        self._progress_at = 0.0
        self._plots: Mapping[str, LivePlot] = {}
        self.activity_plot: LivePlot | None = None
        self.pareto_plot: LivePlot | None = None

    # --- building ------------------------------------------------------------------------------

    def build_left(self, gui: viser.GuiApi) -> None:
        """The ``Baseline`` and ``Tune`` folders of the control panel."""
        with gui.add_folder("Baseline"):
            self.pin = gui.add_button("Pin baseline", icon=viser.Icon.PIN,
                                      hint="Keep the current config and its whole-run preview")
            self.clear = gui.add_button("Clear baseline", icon=viser.Icon.X)
            self.export_baseline = gui.add_button("Export baseline", icon=viser.Icon.DOWNLOAD)
            self.pin.on_click(lambda e: self._on_pin(e.client))
            self.clear.on_click(lambda _e: self.baseline.clear())
            self.export_baseline.on_click(lambda e: self._on_export_baseline(e.client))
        with gui.add_folder("Tune", expand_by_default=False):
            self.group_boxes = {name: gui.add_checkbox(name, on, hint=f"tune the {name}")
                                for name, on in self.groups.items()}
            self.trials = gui.add_number("Trials", 24, min=1, max=10_000, step=1)
            self.workers = gui.add_number("Workers", 1, min=1, max=64, step=1,
                                          hint="processes of the local pool")
            self.objective_boxes = {
                name: gui.add_checkbox(name, name in self.default_objectives,
                                       hint="objective (minimised)")
                for name in self.objectives}
            self.perturbation = gui.add_text(
                "Perturbation", DEFAULT_PERTURBATION,
                hint="what a robust trial's scenarios and the robustness check perturb: "
                     "FIELD=LO:HI draws (mass/damping mismatch, current.speed, "
                     "fault.efficiency, any field) and current=SPEED")
            self.scenarios = gui.add_number(
                "Scenarios", 0, min=0, max=1000, step=1,
                hint="robust tuning: each trial also runs on this many perturbed copies "
                     "(0: nominal only)")
            self.aggregate = gui.add_dropdown("Aggregate", AGGREGATES, initial_value="worst",
                                              hint="an objective over nominal and scenarios")
            self.start = gui.add_button("Start tuning", icon=viser.Icon.PLAYER_PLAY)
            self.stop = gui.add_button("Stop tuning", icon=viser.Icon.PLAYER_STOP)
            self.start.on_click(lambda e: self._on_start(e.client))
            self.stop.on_click(lambda _e: self.job.stop())
            self.progress = gui.add_markdown(self.job.state().progress())
            self.pareto_plot = LivePlot(gui, new_pareto(self._chosen_objectives() or ("",)),
                                        aspect=0.9, config={"displayModeBar": False})
            self.pareto_configs = gui.add_dropdown("Pareto configs", (NO_TRIALS,),
                                                   hint="a trial on the Pareto front")
            self.load_selected = gui.add_button("Load selected", icon=viser.Icon.UPLOAD,
                                                hint="Run the selected trial's config")
            self.load_selected.on_click(lambda e: self._on_load_selected(e.client))
            self.importance = gui.add_markdown("")  # filled once a job has a few trials
            self.samples = gui.add_number("Check samples", 100, min=1, max=100_000, step=1,
                                          hint="perturbed runs of the robustness check")
            self.check_start = gui.add_button("Check robustness", icon=viser.Icon.SHIELD_CHECK,
                                              hint="success rate of the live config under "
                                                   "the perturbation")
            self.check_stop = gui.add_button("Stop check", icon=viser.Icon.PLAYER_STOP)
            self.check_line = gui.add_markdown(self.check.state().markdown())
            self.load_worst = gui.add_button("Load worst case", icon=viser.Icon.UPLOAD,
                                             hint="Run the check's worst failed scenario")
            self.check_start.on_click(lambda e: self._on_check(e.client))
            self.check_stop.on_click(lambda _e: self.check.stop())
            self.load_worst.on_click(lambda e: self._on_load_worst(e.client))

    def build_right(self, gui: viser.GuiApi, nc: int) -> None:
        """The tuning line, the preview metrics table and the ``Constraint activity`` plot (the
        status tab)."""
        self.job_line = gui.add_markdown("")  # empty until a tuning job starts
        self.table = gui.add_markdown(metrics_markdown(None))
        self.activity_plot = LivePlot(gui, new_activity(nc), aspect=0.5,
                                      config={"displayModeBar": False})

    def attach(self, plots: Mapping[str, LivePlot]) -> None:
        """Add the preview and baseline traces to the live plots (hidden until there is one)."""
        self._plots = plots
        for key, signals in OVERLAYS.items():
            live = plots.get(key)
            if live is None:
                continue
            for n, (source, _) in enumerate(signals):
                style = live.stream.trace(source)
                axes = {a: style[a] for a in ("xaxis", "yaxis") if a in style}
                color = (style.get("line") or {}).get("color", PREVIEW_COLOR)
                for kind, line in (("baseline", {"color": BASELINE_COLOR, "width": 2}),
                                   ("preview", {"color": color, "width": 1.5, "dash": "dash"})):
                    live.stream.add_trace(f"{kind} {source}", {
                        "type": "scatter", "mode": "lines", "name": kind, "line": line,
                        "legendgroup": kind, "showlegend": n == 0, "visible": False,
                        "hoverinfo": "skip", "x": [], "y": [], **axes})
            live.update()
        scene = self.server.scene
        blank = polyline_segments(np.zeros((1, 3)), 1)
        self.preview_path = scene.add_line_segments("/preview_path", blank, (255, 127, 14),
                                                    thickness=2.0, thickness_units="screen")
        self.baseline_path = scene.add_line_segments("/baseline_path", blank, (158, 158, 158),
                                                     thickness=2.0, thickness_units="screen")

    # --- callbacks (any thread) ----------------------------------------------------------------

    def _chosen_objectives(self) -> tuple[str, ...]:
        boxes = getattr(self, "objective_boxes", None)
        if boxes is None:
            return self.default_objectives
        return tuple(name for name, box in boxes.items() if box.value)

    def _on_pin(self, client: viser.ClientHandle | None) -> None:
        with self._lock:  # pinned by tick once the preview of this config is there
            self._pin_wanted, self._pin_client = self.runner.latest_config(), client

    def _on_export_baseline(self, client: viser.ClientHandle | None) -> None:
        if client is None:
            return
        base = self.baseline.get()
        if base is None:
            notify(client, "No baseline", "Pin a baseline first.", "warning")
            return
        preset = self.runner.snapshot().preset
        client.send_file_download(files.export_name(f"{preset or 'config'}-baseline"),
                                  files.export_bytes(base.cfg, preset), save_immediately=True)

    def request(self) -> TuneRequest:
        """The Tune folder's choices as a request on the current config (ValueError if bad)."""
        groups = tuple(name for name, box in self.group_boxes.items() if box.value)
        return TuneRequest(self.runner.latest_config(), groups, int(self.trials.value),
                           int(self.workers.value), self._chosen_objectives(),
                           int(self.scenarios.value), str(self.aggregate.value),
                           str(self.perturbation.value))

    def _on_check(self, client: viser.ClientHandle | None) -> None:
        reason = self.check.start(self.runner.latest_config(), str(self.perturbation.value),
                                  int(self.samples.value), int(self.workers.value))
        if reason:
            notify(client, "Robustness check not started", reason, "warning")

    def _on_load_worst(self, client: viser.ClientHandle | None) -> None:
        worst = self.check.state().worst
        if worst is None:
            notify(client, "No worst case", "Run a robustness check that has a failure first.",
                   "warning")
            return
        self.runner.load_config(worst, preset=self.runner.snapshot().preset)
        notify(client, "Worst case loaded", "the run restarted with the worst scenario.")

    def _on_start(self, client: viser.ClientHandle | None) -> None:
        try:
            request = self.request()
        except ValueError as err:
            notify(client, "Tuning not started", str(err), "warning")
            return
        reason = self.job.start(request)
        if reason:
            notify(client, "Tuning refused", reason, "warning")

    def selected_trial(self) -> int | None:
        """Index into the job's trials of the ``Pareto configs`` choice (None if none)."""
        value = str(self.pareto_configs.value)
        if not value.startswith("trial "):
            return None
        number = int(value.split()[1].rstrip(":"))
        for i, trial in enumerate(self.job.state().trials):
            if trial.number == number:
                return i
        return None

    def _on_load_selected(self, client: viser.ClientHandle | None) -> None:
        index = self.selected_trial()
        if index is None:
            notify(client, "Nothing selected", "No trial on the Pareto front yet.", "warning")
            return
        trial = self.job.state().trials[index]
        self.runner.load_config(trial.cfg, preset=self.runner.snapshot().preset)
        notify(client, "Trial loaded", f"trial {trial.number}: the run restarted with it.")

    # --- render thread -------------------------------------------------------------------------

    def objective_values(self, preview: Preview | None) -> tuple[float, ...] | None:
        """The chosen objectives of a preview's metrics, in the job's order (None if unknown)."""
        st = self.job.state()
        if preview is None or not preview.metrics or st.request is None:
            return None
        try:
            return tuple(float(self.objectives[n](preview.metrics))
                         for n in st.request.objectives)
        except (KeyError, TypeError, ValueError):
            return None

    def tick(self, snap: Snapshot, now: float) -> None:
        """Submit the latest config for a preview; draw what changed since the last call."""
        cfg = self.runner.latest_config()
        if cfg is not self._submitted:
            self._submitted = cfg
            self.preview.submit(cfg)
        current = self.preview.latest()
        with self._lock:
            wanted, client = self._pin_wanted, self._pin_client
        if wanted is not None and current is not None and current.cfg == wanted \
                and not self.preview.pending:
            with self._lock:
                self._pin_wanted = None
            try:
                self.baseline.pin(current)
            except ValueError as err:
                notify(client, "Baseline not pinned", str(err), "warning")
        base = self.baseline.get()
        pending = self.preview.pending
        runs = (current.generation if current else 0, self.baseline.version)
        if (*runs, pending) != self._drawn:
            if runs != self._drawn[:2]:
                self._draw_overlays(current, base)
            self._drawn = (*runs, pending)
            self.table.content = metrics_markdown(current, base, pending)
        self._tick_job(current, base, now)
        self._tick_check()
        self._tick_activity(snap)

    def _draw_overlays(self, current: Preview | None, base: Preview | None) -> None:
        runs = {"preview": current.run if current is not None else None,
                "baseline": base.run if base is not None else None}
        for key, signals in OVERLAYS.items():
            live = self._plots.get(key)
            if live is None:
                continue
            data: dict[str, dict[str, Any]] = {}
            for kind, run in runs.items():
                for source, get in signals:
                    if run is None:
                        data[f"{kind} {source}"] = dict(_EMPTY)
                        continue
                    # A long run's whole preview is thinned to what a plot can show: every
                    # point of every trace costs the page on each redraw of the plot.
                    t, y = decimate(run.t, np.asarray(get(run), dtype=float))
                    data[f"{kind} {source}"] = {"x": t.astype(np.float32),
                                                "y": y.astype(np.float32), "visible": True}
            live.update(data)
        for handle, run in ((self.preview_path, runs["preview"]),
                            (self.baseline_path, runs["baseline"])):
            points = run.trail if run is not None else np.zeros((1, 3))
            points = _thin(to_display(points), PATH_POINTS)
            handle.points = polyline_segments(points, max(1, len(points) - 1), dashed=True)
            handle.visible = run is not None

    def _tick_job(self, current: Preview | None, base: Preview | None, now: float) -> None:
        st = self.job.state()
        selected = self.selected_trial()
        key = (st, current.generation if current else 0, self.baseline.version, selected)
        if key != self._drawn_job:
            self._drawn_job, self._progress_at = key, now
            self._draw_job(st, current, base, selected)
        elif st.active and now - self._progress_at >= 0.5:  # the ETA moves with the clock
            self._progress_at = now
            self._show_progress(st)

    def _show_progress(self, st: JobState) -> None:
        text = st.progress()
        if text != self.progress.content:
            self.progress.content = text
        line = "" if st.state == "idle" else f"**{text}**"
        if line != self.job_line.content:
            self.job_line.content = line

    def _draw_job(self, st: JobState, current: Preview | None, base: Preview | None,
                  selected: int | None) -> None:
        self._show_progress(st)
        assert self.pareto_plot is not None
        names = st.request.objectives if st.request is not None else ()
        layout = {"xaxis": {"title": {"text": names[0] if names else ""}},
                  "yaxis": {"title": {"text": names[1] if len(names) > 1 else
                                      (names[0] if names else "")}}}
        if len(names) == 1:
            layout["xaxis"]["title"]["text"] = "trial"
        self.pareto_plot.update(pareto_data(st, self.objective_values(current),
                                            self.objective_values(base), selected),
                                layout=layout)
        self._draw_importance(st)
        options = [self._option(st, i) for i in sorted(
            st.front, key=lambda i: st.trials[i].values)] or [NO_TRIALS]
        if tuple(options) != tuple(self.pareto_configs.options):
            keep = self.pareto_configs.value
            self.pareto_configs.options = tuple(options)
            if keep in options:
                self.pareto_configs.value = keep

    def _draw_importance(self, st: JobState) -> None:
        # Recomputed every few trials and at the end, not per trial: a fit over all trials.
        n = len(st.trials)
        if st.request is None or (st.job, n) == self._importance_of or (
                st.active and n % 4 != 0):
            return
        self._importance_of = (st.job, n)
        try:
            text = importance_markdown(st.request, st.trials)
        except Exception as err:  # a statistic must never stop the page
            text = f"importance unavailable: {type(err).__name__}: {err}"
        if text != self.importance.content:
            self.importance.content = text

    @staticmethod
    def _option(st: JobState, i: int) -> str:
        trial = st.trials[i]
        names = st.request.objectives if st.request is not None else ()
        values = ", ".join(f"{n} {v:.4g}" for n, v in zip(names, trial.values, strict=False))
        return f"trial {trial.number}: {values}"

    def _tick_check(self) -> None:
        st = self.check.state()
        if st != self._drawn_check and hasattr(self, "check_line"):
            self._drawn_check = st
            self.check_line.content = st.markdown()

    def _tick_activity(self, snap: Snapshot) -> None:
        if snap.seq == self._drawn_seq or self.activity_plot is None:
            return
        self._drawn_seq = snap.seq
        activity = getattr(snap.main, "activity", None)
        self.activity_plot.update(activity_data(activity, snap.cfg.mpc.nc))

    def stop_all(self, timeout: float = 2.0) -> None:
        """Stop tuning, the robustness check and the preview worker (shutdown)."""
        self.job.stop()
        self.check.stop()
        self.job.join(timeout)
        self.check.join(timeout)
        self.preview.stop(timeout)

