"""The web app: a viser server, the simulation runner, and the render loop that joins them.

Threads: the runner's simulation thread; viser's own threads (websocket, callback pool); and
the render loop (the main thread under ``serve_forever``, a helper thread under ``start``). The
render loop reads the runner's latest snapshot, commits settled GUI edits, moves the scene at
~30 Hz inside short ``server.atomic()`` blocks and refreshes every plot together at ``plot_hz``
(one batch, so that a browser draws them in one frame). Several browsers share one simulation
and one set of widgets; a browser that leaves changes nothing.
"""

from __future__ import annotations

import contextlib
import dataclasses
import sys
import threading
import time
import traceback
from collections import deque
from pathlib import Path

import numpy as np
import plotly.graph_objects as go
import viser

from uuv_dash.config import RunConfig
from uuv_dash.dashboard import camera, loop_safe, plotly_page
from uuv_dash.dashboard.panels import Panels, notify
from uuv_dash.dashboard.plots import PLOTS, fill
from uuv_dash.dashboard.replay import ReplayData
from uuv_dash.dashboard.replay_panel import RecordingsUi
from uuv_dash.dashboard.runner import SimRunner, Snapshot
from uuv_dash.dashboard.scene import SceneView, to_display
from uuv_dash.dashboard.status import status_markdown
from uuv_dash.dashboard.stream import LivePlot
from uuv_dash.dashboard.tune_panel import TuneUi
from uuv_dash.dashboard.tuning import (
    DEFAULT_OBJECTIVES,
    Tuner,
    objective_functions,
    optuna_tuner,
)
from uuv_dash.dashboard.uplots import LiveCharts
from uuv_dash.presets import PRESET_DIR
from uuv_dash.studies.space import DEFAULT_GROUPS

LOCAL_HOSTS = ("127.0.0.1", "localhost", "::1")
# viser 1.1's client sizes a plot as height = width * aspect (its docstring says width/height).
PLOT_ASPECT = {"thrust": 0.55, "velocity": 0.95, "jump": 0.8, "error": 0.6, "force": 0.8}
PLOT_CONFIG = {"displayModeBar": False}
PLOT_PATHS = ("uplot", "stream", "figure")
"""How the live plots reach the browser: ``uplot`` (the default) draws them on viser's uPlot
charts and sends data only (:mod:`~uuv_dash.dashboard.uplots`), refreshed with the scene;
``stream`` sends each refresh's data into a plotly figure serialised once
(:mod:`~uuv_dash.dashboard.stream`); ``figure`` refills a ``go.Figure`` and lets viser validate
and serialise all of it. The two plotly paths are kept as the benchmark's baselines."""
PLOTLY_HZ = 5.0
"""The plotly paths' default refresh rate (a plotly redraw costs the page 25-35 ms)."""


class Dashboard:
    """The dashboard of one simulation.

    Args:
        cfg: Initial config; ``preset`` names the preset it came from.
        presets_dir: Folder whose ``*.json`` files the preset dropdown offers (default: the
            shipped presets, found through the package, whatever the working directory).
        host, port: Where to listen (port 0: any free port, see :attr:`port`).
        comparison: Start with this baseline running beside the main controller.
        speed, playing: Initial pacing (see :class:`SimRunner`).
        scene_hz, plot_hz: Render rates of the 3D scene and of each plot (default: with the
            scene on the uPlot path, :data:`PLOTLY_HZ` on the plotly ones).
        plot_path: One of :data:`PLOT_PATHS`.
        loop: Replay the scenario from t = 0 at its end (the ``Loop`` checkbox).
        compile_first: Compile the numeric kernels in the simulation thread after the page is
            served (the status says so meanwhile), instead of before.
        tuner: The search behind ``Start tuning`` (default: ``uuv_dash.studies.tune`` on the local
            process pool).
        replay: A recording to show at the start (``dash --replay FILE``; the live run waits
            paused until ``Back to live``).
    """

    def __init__(self, cfg: RunConfig, *, preset: str = "", presets_dir: Path = PRESET_DIR,
                 host: str = "127.0.0.1", port: int = 8080, comparison: str | None = None,
                 speed: float | None = 1.0, playing: bool = True, scene_hz: float = 30.0,
                 plot_hz: float | None = None, plot_path: str = "uplot", loop: bool = True,
                 compile_first: bool = False, tuner: Tuner | None = None,
                 replay: str | ReplayData | None = None) -> None:
        if plot_path not in PLOT_PATHS:
            raise ValueError(f"plot_path must be one of {', '.join(PLOT_PATHS)}, "
                             f"not {plot_path!r}")
        self.plot_path = plot_path
        if host not in LOCAL_HOSTS:
            print(f"warning: the dashboard listens on {host}: anyone who can reach this port "
                  "can watch and change the simulation", file=sys.stderr)
        self.runner = SimRunner(cfg, preset=preset, comparison=comparison, speed=speed,
                                playing=playing, loop=loop, compile_first=compile_first)
        loop_safe.install()  # before the server builds its message buffers
        self.server = viser.ViserServer(host=host, port=port, verbose=False)
        plotly_page.install(self.server)  # before the first plot: see plotly_page
        self.server.gui.configure_theme(control_width="medium", show_share_button=False,
                                        brand_color=(20, 110, 180))
        self.server.gui.set_panel_label("UUV MPC-SMC dashboard")
        self.scene_period = 1.0 / scene_hz
        if plot_hz is None:
            plot_hz = scene_hz if plot_path == "uplot" else PLOTLY_HZ
        self.plot_period = 1.0 / plot_hz
        self.plot_ms: deque[float] = deque(maxlen=200)
        """Recent plot refresh times in the render loop (frame, serialise, queue), ms."""
        self._stop = threading.Event()
        self._wake = threading.Event()
        """Set to start the next render-loop turn at once: a published preview, a new edit."""
        self._thread: threading.Thread | None = None
        self._framed: tuple[int, int, object] | None = None
        self.render_errors = 0
        """Render-loop turns that raised (each distinct error is printed once)."""

        self.server.gui.main_panel.dock_left()
        self.server.gui.main_panel.set_width(330)
        self.panels = Panels(self.server, self.runner, presets_dir)
        self.tune = TuneUi(self.server, self.runner, tuner or optuna_tuner, DEFAULT_GROUPS,
                           objective_functions(), DEFAULT_OBJECTIVES)
        self.tune.build_left(self.server.gui)
        self.recordings = RecordingsUi(self.server, self.runner, replay)
        self._build_plot_panel()
        self.scene = SceneView(self.server, cfg)
        self.tune.preview.on_publish = self._wake.set
        self.panels.on_edit = self._wake.set
        self.tune.attach(self.live)  # the plotly overlays (the uPlot charts draw their own)
        self.server.on_client_connect(self._on_connect)

    @property
    def port(self) -> int:
        return self.server.get_port()

    def _build_plot_panel(self) -> None:
        """The right panel: live plots in the first tab (in view at 1500 x 950 without
        scrolling), the status with the whole-run preview table and the constraint activity in
        the second."""
        gui = self.server.gui
        panel = gui.add_panel()
        # Placed before it is filled: a page places a panel docked from the start only if its
        # dock command came first; otherwise the page floats it, draws its plots and then
        # moves it, re-mounting every plot in it (docs/reliability.md, F17).
        panel.dock_right()
        panel.set_width(480)
        snap = self.runner.snapshot()
        self.plots: dict[str, viser.GuiPlotlyHandle] = {}
        self.live: dict[str, LivePlot] = {}
        self.figures: dict[str, go.Figure] = {}
        self.charts: LiveCharts | None = None
        with panel.add_tab("Live plots", viser.Icon.CHART_LINE) as tab:
            if self.plot_path == "uplot":
                self.charts = LiveCharts(gui, tab, snap)
            for key, (new, frame) in PLOTS.items() if self.plot_path != "uplot" else ():
                if self.plot_path == "stream":
                    live = LivePlot(gui, new(), aspect=PLOT_ASPECT[key], config=PLOT_CONFIG)
                    first = frame(snap)
                    live.update(first.traces, layout=first.layout)
                    self.live[key], self.plots[key] = live, live.handle
                else:
                    fig = fill(new(), frame(snap))
                    self.figures[key] = fig
                    self.plots[key] = gui.add_plotly(fig, aspect=PLOT_ASPECT[key],
                                                     config=PLOT_CONFIG)
        with panel.add_tab("Status and preview", viser.Icon.TABLE):
            self.status = gui.add_markdown(status_markdown(snap))
            self.tune.build_right(gui, snap.cfg.mpc.nc)
        self._plot_seq = {key: -1 for key in PLOTS}

    # --- lifecycle -------------------------------------------------------------------------------

    def start(self) -> None:
        """Start the simulation and the render loop in background threads (tests, notebooks)."""
        self.runner.start()
        self._thread = threading.Thread(target=self._render_loop, name="uuv-render", daemon=True)
        self._thread.start()

    def serve_forever(self) -> None:
        """Run until Ctrl-C, with the render loop on the calling thread."""
        self.runner.start()
        print(f"dashboard: http://{self.server.get_host()}:{self.port}", file=sys.stderr)
        try:
            self._render_loop()
        except KeyboardInterrupt:
            pass
        finally:
            self.stop()

    def stop(self) -> None:
        """Stop the render loop, the simulation thread and the server."""
        self._stop.set()
        self._wake.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(2.0)
        self.tune.stop_all()
        self.runner.stop()
        self.server.stop()

    # --- render loop -----------------------------------------------------------------------------

    def _on_connect(self, client: viser.ClientHandle) -> None:
        snap = self.runner.snapshot()
        frame_camera(client, self.scene.framed_points(snap), to_display(snap.reference_path))

    def _render_loop(self) -> None:
        self._next_plot = time.monotonic()
        self._last_status = 0.0
        last_error = ""
        while not self._stop.is_set():
            start = time.monotonic()
            try:
                self._tick(start)
            except Exception as err:  # keep drawing: one bad frame must not freeze the page
                self.render_errors += 1
                if repr(err) != last_error:
                    last_error = repr(err)
                    traceback.print_exc(file=sys.stderr)
            # Woken early by a published preview or an edit, so neither waits for the next
            # turn (up to a scene period: 100 ms at 10 Hz) on its way to the page.
            self._wake.wait(max(0.0, self.scene_period - (time.monotonic() - start)))
            self._wake.clear()

    def _tick(self, start: float) -> None:
        """One render-loop turn: edits, notices, scene, the plots at ``plot_hz``, the status."""
        live = self.runner.snapshot()
        self.panels.tick(live, start)
        self.recordings.tick()
        for notice in self.runner.drain_notices():
            for client in list(self.server.get_clients().values()):
                notify(client, notice.title, notice.body, notice.level)
        if not self.server.get_clients():
            return  # nobody is watching: a browser that connects gets the state replayed
        snap = self.recordings.present(live, start)  # live, a replay, or a recording as ghost
        self._frame_cameras(snap)
        self.scene.update(snap)
        self.tune.tick(live, start)
        if start >= self._next_plot:
            # Every plot in one turn and one message batch, so that a page draws them all in one
            # frame: a page whose frames come slower than the plots' period then still draws
            # every refresh, where one plot per turn let two refreshes of a plot meet in a frame
            # and lost one (docs/performance.md, "What limits the browser").
            with self.server.atomic():
                if self.charts is not None:
                    self._refresh_charts(snap)
                if self.live or self.figures:
                    # A replay's window goes on past its time: the plotly plots, which have
                    # no cursor, draw it up to that time (once for all of them).
                    past = (snap if snap.main.now is None
                            else dataclasses.replace(snap, main=snap.main.past()))
                    for key in self.live or self.figures:
                        self._refresh_plot(key, past)
            # Fixed cadence (not "now + interval") so slow turns do not lower the rate; after a
            # long stall, start afresh instead of bursting.
            self._next_plot = max(self._next_plot + self.plot_period, start - 0.5)
        if start - self._last_status >= 0.25:
            self._last_status = start
            text = status_markdown(snap)
            if text != self.status.content:
                self.status.content = text

    def _refresh_charts(self, snap: Snapshot) -> None:
        assert self.charts is not None
        t0 = time.perf_counter()
        preview, base = self.tune.preview.latest(), self.tune.baseline.get()
        if self.charts.refresh(snap, preview.run if preview is not None else None,
                               base.run if base is not None else None):
            self.plot_ms.append((time.perf_counter() - t0) * 1e3)

    def _refresh_plot(self, key: str, snap: Snapshot) -> None:
        if self._plot_seq[key] == snap.seq:
            return
        t0 = time.perf_counter()
        frame = PLOTS[key][1](snap)
        if self.plot_path == "stream":
            self.live[key].update(frame.traces, layout=frame.layout)
        else:
            # Reassigning the same mutated figure: viser validates and serialises all of it.
            self.plots[key].figure = fill(self.figures[key], frame)
        self.plot_ms.append((time.perf_counter() - t0) * 1e3)
        self._plot_seq[key] = snap.seq

    def _frame_cameras(self, snap: Snapshot) -> None:
        """Frame every camera on the whole path and the vehicle after a preset switch, a config
        load or a new reference; otherwise leave the user's camera alone.

        A load (preset, upload, trial) and a restarting edit both bump ``cfg_version`` and
        ``run_id`` together; a replay from t = 0 (``Loop``) or a new comparison bumps only
        ``run_id``, a hot edit only ``cfg_version``: neither moves the camera unless the
        reference itself changed.
        """
        cfg = snap.cfg
        key = (cfg.reference, cfg.sim.duration)
        if self._framed is None:
            self._framed = (snap.run_id, snap.cfg_version, key)
            return
        run_id, version, framed_key = self._framed
        loaded = snap.run_id != run_id and snap.cfg_version != version
        if not loaded and key == framed_key:
            if snap.run_id != run_id or snap.cfg_version != version:
                self._framed = (snap.run_id, snap.cfg_version, framed_key)
            return
        self._framed = (snap.run_id, snap.cfg_version, key)
        points, path = self.scene.framed_points(snap), to_display(snap.reference_path)
        for client in list(self.server.get_clients().values()):
            frame_camera(client, points, path)


def frame_camera(client: viser.ClientHandle, points: np.ndarray,
                 centre_on: np.ndarray | None = None) -> None:
    """Point ``client``'s camera at ``points`` (display coordinates; the target at the centre
    of ``centre_on``'s box, see ``camera.frame``), with the field of view and canvas aspect the
    page last reported (viser's defaults before it has)."""
    try:
        fov, aspect = float(client.camera.fov), float(client.camera.aspect)
    except (AssertionError, ZeroDivisionError):  # no camera report from the page yet
        fov, aspect = camera.DEFAULT_FOV, 1.0
    if not (np.isfinite(fov) and np.isfinite(aspect)) or fov <= 0 or aspect <= 0:
        fov, aspect = camera.DEFAULT_FOV, 1.0
    position, look_at = camera.frame(points, fov, aspect, centre_on=centre_on)
    with contextlib.suppress(Exception):  # a page that left meanwhile has no camera
        client.camera.up_direction = (0.0, 0.0, 1.0)
        client.camera.position = position
        client.camera.look_at = look_at
