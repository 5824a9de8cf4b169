"""The ``Recordings`` folder: record the live run, replay a recording, compare with one.

* **Record** (a checkbox): from the next control period, the live run is written as a
  recording (``uuv_dash.recording.Recorder``, in the simulation thread, with every live change
  and its class). Unticking it, a reset or a restart finishes the file: it is saved to the
  ``Save to`` path when one is given (on the machine running the dashboard), otherwise every
  browser is offered it as a download.
* **Open recording** (an upload, or ``dash --replay FILE``): the page shows the recording
  instead of the live run, which pauses: the same scene and plots, a time slider, Play/Pause
  and a speed. ``Back to live`` returns to the live run (playing again if it was).
* **Compare with recording**: the open recording is drawn as the comparison ghost beside the
  live run, at the live run's time (the live run's own comparison controller is turned off).

The render loop calls :meth:`RecordingsUi.present` with the live snapshot and draws what it
returns; GUI callbacks only set state that the next turn reads.
"""

from __future__ import annotations

import dataclasses
import io
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import viser

from uuv_dash.changes import classify
from uuv_dash.config import RunConfig
from uuv_dash.dashboard.panels import notify
from uuv_dash.dashboard.replay import REPLAY_SPEEDS, ReplayClock, ReplayData
from uuv_dash.dashboard.runner import SimRunner, Snapshot
from uuv_dash.dashboard.widgets import on_client_value
from uuv_dash.recording.assemble import warm
from uuv_dash.recording.reader import RecordingError
from uuv_dash.recording.writer import Recorder

MAX_UPLOAD = 200 * 1024 * 1024
"""Largest recording accepted from a browser (about five simulated hours)."""


class LiveRecorder:
    """Records the live run: :meth:`period` is the runner's per-period hook (simulation
    thread); :meth:`start` and :meth:`stop` come from GUI callbacks."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._rec: Recorder | None = None
        self._buffer: io.BytesIO | None = None
        self._target: Path | None = None
        self._cfg: RunConfig | None = None
        self._last_t = -1.0
        self._wanted = False
        self.errors: list[str] = []
        """Why recordings ended early, not yet notified."""
        self.finished: list[tuple[str, bytes | None, Path | None]] = []
        """Finished recordings not yet handed out: (file name, bytes or None, saved path)."""

    def start(self, target: str) -> None:
        """Record from the next period; to ``target`` (a path) or, if empty, into memory."""
        with self._lock:
            self._wanted = True
            self._target = Path(target).expanduser() if target.strip() else None

    def stop(self) -> None:
        with self._lock:
            self._wanted = False
            self._finish()

    def _finish(self) -> None:
        if self._rec is None:
            return
        self._rec.finish()
        name = self._target.name if self._target else time.strftime("run-%Y%m%d-%H%M%S.mcap")
        data = self._buffer.getvalue() if self._buffer is not None else None
        self.finished.append((name, data, self._target))
        self._rec, self._buffer, self._cfg = None, None, None

    def period(self, rec: Any, cfg: RunConfig) -> None:
        """One period of the live run (``StepRecord``) and the config it ran with. A failure
        (a full disk, a path that cannot be written) ends the recording with a notice."""
        try:
            self._period(rec, cfg)
        except Exception as err:  # the simulation thread must go on
            with self._lock:
                self._wanted = False
                if self._rec is not None:
                    self._rec.abort()
                self._rec, self._buffer, self._cfg = None, None, None
                self.errors.append(f"{type(err).__name__}: {err}")

    def _period(self, rec: Any, cfg: RunConfig) -> None:
        with self._lock:
            if not self._wanted:
                return
            if self._rec is not None and rec.t <= self._last_t:  # a reset: time went back
                self._finish()
                self._wanted = False
                return
            if self._rec is None:
                start = cfg
                if self._target is not None:
                    self._target.parent.mkdir(parents=True, exist_ok=True)
                    self._rec = Recorder(self._target, start)
                else:
                    self._buffer = io.BytesIO()
                    self._rec = Recorder(self._buffer, start)
                self._cfg = cfg
            elif cfg is not self._cfg and cfg != self._cfg:
                assert self._cfg is not None
                # it applied from the start of this period, the end of the last one
                self._rec.config_change(self._last_t, cfg, classify(self._cfg, cfg).value)
                self._cfg = cfg
            self._rec.period(rec)
            self._last_t = float(rec.t)

    def take_finished(self) -> tuple[list[tuple[str, bytes | None, Path | None]], list[str]]:
        """The finished recordings and the errors since the last call."""
        with self._lock:
            out, errors, self.finished, self.errors = self.finished, self.errors, [], []
        return out, errors


class RecordingsUi:
    """The folder's widgets and state; ``present`` and ``tick`` run in the render loop."""

    def __init__(self, server: viser.ViserServer, runner: SimRunner,
                 replay: str | ReplayData | None = None) -> None:
        self.server, self.runner = server, runner
        self.recorder = LiveRecorder()
        runner.period_hook = self.recorder.period
        # the recording's kernels loaded now, not in the simulation thread at the first chunk
        threading.Thread(target=warm, name="recording-warm", daemon=True).start()
        self.data: ReplayData | None = None
        self.clock = ReplayClock(1.0)
        self.mode = "live"  # "live", "replay" or "compare"
        self._seq = 0
        self._shown_t = -1.0
        self._resume = False
        self._build()
        if replay is not None:
            self.open(replay if isinstance(replay, ReplayData) else ReplayData(replay))

    def _build(self) -> None:
        gui = self.server.gui
        with gui.add_folder("Recordings", expand_by_default=True):
            self.record = gui.add_checkbox("Record", False,
                                           hint="record the live run to MCAP (docs/recording.md)")
            self.save_to = gui.add_text("Save to", "", hint="a path on the dashboard's machine; "
                                        "empty: offered as a download when recording stops")
            self.upload = gui.add_upload_button(
                "Open recording", icon=viser.Icon.FILE_UPLOAD, mime_type=".mcap",
                hint="replay an MCAP recording of uuv-dash (up to 200 MB)")
            self.info = gui.add_markdown("No recording open.")
            self.slider = gui.add_slider("Replay time", 0.0, 1.0, 0.1, 0.0, disabled=True)
            self.play = gui.add_button("Play replay", icon=viser.Icon.PLAYER_PLAY,
                                       disabled=True)
            self.speed = gui.add_dropdown("Replay speed", [f"{s:g}x" for s in REPLAY_SPEEDS],
                                          initial_value="1x", disabled=True)
            self.compare = gui.add_button("Compare with recording", disabled=True)
            self.live = gui.add_button("Back to live", disabled=True)
        # The page's own value, read as it lands (the render loop writes these widgets too).
        on_client_value(self.record, self._on_record, slow=True)  # finishing writes a file
        self.upload.on_upload(self._on_upload)
        on_client_value(self.slider, self._on_slider)
        self.play.on_click(lambda _: self._toggle_play())
        on_client_value(self.speed, self._on_speed)
        self.compare.on_click(lambda _: self._set_mode("compare"))
        self.live.on_click(lambda _: self._set_mode("live"))

    # --- callbacks (viser's event loop, or a thread: widgets.on_client_value) --------------

    def _on_record(self, value: bool, client: viser.ClientHandle) -> None:
        if value:
            self.recorder.start(self.save_to.value)
        else:
            self.recorder.stop()

    def _on_upload(self, event: viser.GuiEvent) -> None:
        upload = self.upload.value
        if len(upload.content) > MAX_UPLOAD:
            notify(event.client, "Recording rejected", f"{upload.name}: larger than "
                   f"{MAX_UPLOAD // 2**20} MB", "error")
            return
        with tempfile.NamedTemporaryFile(suffix=".mcap") as f:
            f.write(upload.content)
            f.flush()
            try:
                data = ReplayData(f.name, name=upload.name)
            except (RecordingError, OSError) as err:
                notify(event.client, f"Recording rejected: {upload.name}",
                       str(err).replace(f.name, upload.name), "error")
                return
        self.open(data)
        notify(event.client, "Recording open", f"{upload.name}: {len(data.t)} periods, "
               f"{data.duration:g} s. Back to live returns to the running simulation.")

    def _on_slider(self, value: float, client: viser.ClientHandle) -> None:
        if self.data is None:
            return
        t = float(value)
        if t < self.clock.t:
            self.data.seeks += 1  # the trail is drawn afresh
        self.clock.seek(t)
        if self.mode == "live":
            self._set_mode("replay")

    def _on_speed(self, value: str, client: viser.ClientHandle) -> None:
        self.clock.speed = float(value.rstrip("x"))

    def _toggle_play(self) -> None:
        if self.data is None:
            return
        if self.mode != "replay":
            self._set_mode("replay")
        if self.clock.playing:
            self.clock.playing = False
        else:
            if self.clock.t >= self.clock.duration:
                self.data.seeks += 1
            self.clock.play()

    # --- state changes -------------------------------------------------------------------------

    def open(self, data: ReplayData) -> None:
        """Show ``data`` (a recording) from its start, paused; the live run pauses."""
        self.data = data
        self.clock = ReplayClock(data.duration, speed=self.clock.speed)
        self.slider.max = max(data.duration, data.period)
        self.slider.step = data.period
        self.slider.value = 0.0
        for w in (self.slider, self.play, self.speed, self.compare):
            w.disabled = False
        self.info.content = (f"**{data.name}**: {data.cfg.controller}, {len(data.t)} periods "
                             f"of {data.period:g} s ({data.duration:g} s)")
        self._set_mode("replay")

    def _set_mode(self, mode: str) -> None:
        if self.data is None:
            mode = "live"
        if mode == self.mode:
            return
        snap = self.runner.snapshot()
        if mode == "replay":
            self._resume = self._resume or snap.playing
            self.runner.pause()  # the live run waits while the page shows the recording
        elif self._resume:
            self.runner.play()
            self._resume = False
        if mode == "compare" and snap.ghost is not None:
            self.runner.set_comparison(None)  # one ghost: the recording
        if mode != "replay":
            self.clock.playing = False
        self.mode = mode
        self.live.disabled = mode == "live"
        self.compare.disabled = mode == "compare"

    # --- render loop ----------------------------------------------------------------------------

    def present(self, live: Snapshot, now: float) -> Snapshot:
        """What the page draws this turn: the live snapshot, the recording at the replay's
        time, or the live one with the recording as its ghost."""
        data = self.data
        if data is None or self.mode == "live":
            return live
        if self.mode == "compare":
            return dataclasses.replace(live, ghost=dataclasses.replace(
                data.view(live.t), controller=f"recording ({data.cfg.controller})"))
        t = self.clock.tick(now)
        if t != self._shown_t:
            self._shown_t = t
            self._seq += 1
            self.slider.value = round(t / data.period) * data.period
            self.play.label = "Pause replay" if self.clock.playing else "Play replay"
        if not self.clock.playing and self.play.label != "Play replay":
            self.play.label = "Play replay"
        return data.snapshot(t, -self._seq - 1, self.clock.playing, self.clock.speed)

    def tick(self) -> None:
        """Hand out finished live recordings: saved (notified) or offered as downloads."""
        done, errors = self.recorder.take_finished()
        if not done and not errors:
            return
        clients = list(self.server.get_clients().values())
        if self.record.value:
            self.record.value = False  # a reset or an error ended it
        for why in errors:
            for client in clients:
                notify(client, "Recording stopped", why, "error")
        for name, data, path in done:
            for client in clients:
                if data is None:
                    notify(client, "Recording saved", f"{path}")
                else:
                    client.send_file_download(name, data, save_immediately=True)
