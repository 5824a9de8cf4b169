"""The control panel: folders of config-bound widgets, run controls, export and import.

Who does what (see ``runner.py`` for the simulation side):

* A widget callback (viser's thread pool) only records the new value with its client and a
  timestamp (:meth:`Panels._record`). Run buttons and dropdowns queue a runner command.
* The render loop calls :meth:`Panels.tick` at ~30 Hz and commits edits: proposes them to the
  runner, which validates each against the whole config first. A slider sends every value
  while dragged: its first value is committed at once and then the newest one at most every
  ``throttle_s`` (0.25 s), so a drag is a few proposals a second, never a flood, the preview
  follows it, and the value it is released at is always applied. A number box sends every
  keystroke: its value is committed once it has been quiet for ``settle_s``. A rejected edit
  (e.g. Nc > Np) raises a notification with the ConfigError text to the client who made it,
  and the widget is set back to the running value here, in the render thread (the
  simulation thread never writes widgets) -- once the widget has been quiet for ``revert_s``
  after the rejection. A value typed in steps passes through values that are not legal
  ("-0" on the way to "-0.05" for a limit that must be negative); reverting one of those at
  once would rewrite the box under the user's next keystrokes. A newer value of the widget
  drops the pending revert (and its notice) and is committed on its own.
* When the config changes for any other reason (another browser, a preset, an upload), ``tick``
  shows the new values in every widget that has no edit in flight.

Programmatic writes (``handle.value = x``) fire callbacks synchronously with ``client=None``;
those are ignored, so showing a value never proposes it back.
"""

from __future__ import annotations

import contextlib
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import viser

from uuv_dash.config import CONTROLLER_NAMES, ConfigError, RunConfig, with_values
from uuv_dash.dashboard import files
from uuv_dash.dashboard.runner import SPEEDS, SimRunner, Snapshot
from uuv_dash.dashboard.widgets import (
    Binding,
    checkbox,
    dropdown,
    number,
    on_client_value,
    slider,
    tuned_slider,
)
from uuv_dash.presets import load_preset, preset_names
from uuv_dash.vehicles import shipped_vehicles

DOF_LABELS = ("u", "v", "w", "r")
POSE_LABELS = ("x", "y", "z", "psi")
CUSTOM_VEHICLE = "(custom)"
"""The vehicle choice's entry for a config whose vehicle data is not a shipped vehicle's."""
SPEED_LABELS = {f"x{s:g}": s for s in SPEEDS} | {"max": None}
NO_COMPARISON = "none"
UPLOADED = "(uploaded)"


def notify(client: viser.ClientHandle | None, title: str, body: str, level: str = "info") -> None:
    """A notification to one browser (ignored if it has gone)."""
    if client is None:
        return
    color = {"error": "red", "warning": "yellow"}.get(level, "blue")
    # A client that disconnected meanwhile has nobody to tell.
    with contextlib.suppress(Exception):
        client.add_notification(title, body, color=color, with_close_button=True,
                                auto_close_seconds=10.0 if level != "error" else 20.0)


@dataclass
class _Edit:
    binding: Binding
    client: viser.ClientHandle | None
    stamp: float
    value: Any = None
    """The widget value the page sent (what is proposed: not the widget's value when the
    edit is committed, which our own mirroring may have written since)."""


class Panels:
    """Builds the control panel on ``server.gui`` (shared by every browser) and runs its edits."""

    def __init__(self, server: viser.ViserServer, runner: SimRunner, presets_dir: Path,
                 settle_s: float = 0.2, throttle_s: float = 0.25,
                 revert_s: float = 1.0) -> None:
        self.server, self.runner = server, runner
        self.presets_dir = presets_dir
        self.settle_s = settle_s
        self.throttle_s = throttle_s
        self.revert_s = revert_s
        self._committed: dict[str, float] = {}
        """Field key -> when a slider's value was last proposed (render-loop clock)."""
        self.proposals = 0
        """Edits proposed to the runner so far (accepted or not)."""
        self.on_edit: Callable[[], None] | None = None
        """Called (from viser's callback pool) when a slider starts moving: wakes the render
        loop, so its first value is proposed at once."""
        self.bindings: list[Binding] = []
        self._edits: dict[str, _Edit] = {}
        self._reverts: set[str] = set()
        self._rejected: dict[str, tuple[_Edit, ConfigError, float]] = {}
        """Field key -> a rejected edit, its error and when, until its revert is due (render
        thread only)."""
        self._lock = threading.Lock()
        self._shown_cfg: RunConfig | None = None
        self._shown_state: tuple[Any, ...] = ()
        snap = runner.snapshot()
        cfg = runner.latest_config()
        gui = server.gui
        with gui.add_folder("Run"):
            self._build_run(gui, snap)
        with gui.add_folder("Scenario"):
            self._build_scenario(gui, cfg, snap)
        with gui.add_folder("MPC"):
            self._build_mpc(gui, cfg)
        with gui.add_folder("SMC", expand_by_default=False):
            self._build_smc(gui, cfg)
        with gui.add_folder("Limits", expand_by_default=False):
            self._build_limits(gui, cfg)
        with gui.add_folder("Plant", expand_by_default=False):
            self._build_plant(gui, cfg)
        with gui.add_folder("Config"):
            self._build_config(gui)
        self.faults_folder = gui.add_folder("Faults", expand_by_default=False)
        self._fault_bindings: list[Binding] = []
        self._build_faults(cfg)
        self._shown_cfg = cfg

    # --- building ------------------------------------------------------------------------------

    def _bind(self, binding: Binding) -> Binding:
        self.bindings.append(binding)
        on_client_value(binding.handle,
                        lambda value, client, b=binding: self._record(b, client, value))
        return binding

    @staticmethod
    def _on_click(handle: Any, action: Callable[[viser.ClientHandle | None], None]) -> None:
        handle.on_click(lambda event: action(event.client))

    def _build_run(self, gui: viser.GuiApi, snap: Snapshot) -> None:
        self.play = gui.add_button("Play", icon=viser.Icon.PLAYER_PLAY)
        self.pause = gui.add_button("Pause", icon=viser.Icon.PLAYER_PAUSE)
        self.step = gui.add_button("Step", icon=viser.Icon.PLAYER_TRACK_NEXT,
                                   hint="Pause and advance one control period")
        self.reset = gui.add_button("Reset", icon=viser.Icon.REFRESH,
                                    hint="Back to the initial state at t = 0")
        self._on_click(self.play, lambda _c: self.runner.play())
        self._on_click(self.pause, lambda _c: self.runner.pause())
        self._on_click(self.step, lambda _c: self.runner.step())
        self._on_click(self.reset, lambda _c: self.runner.reset())
        self.speed = gui.add_dropdown("Speed", tuple(SPEED_LABELS),
                                      initial_value=self._speed_label(snap.speed),
                                      hint="Simulated seconds per wall-clock second")
        on_client_value(self.speed, self._on_speed)
        self.loop = gui.add_checkbox("Loop", snap.loop,
                                     hint="Replay the scenario from the start when it ends")
        on_client_value(self.loop, self._on_loop)

    def _build_scenario(self, gui: viser.GuiApi, cfg: RunConfig, snap: Snapshot) -> None:
        names = preset_names(self.presets_dir)
        options = (*names, UPLOADED)
        self.preset = gui.add_dropdown("Preset", options,
                                       initial_value=snap.preset if snap.preset in names
                                       else options[-1],
                                       hint=f"Configs in {self.presets_dir}; choosing one restarts")
        on_client_value(self.preset, self._on_preset_choice)
        self.reload = gui.add_button("Reload preset", icon=viser.Icon.FILE_IMPORT,
                                     hint="Discard edits: load the selected preset again")
        self._on_click(self.reload, self._load_preset)
        self._bind(dropdown(gui, "Controller", "controller", cfg))
        self._bind(number(gui, "Duration (s)", "sim.duration", cfg, step=1.0))
        ghost = snap.ghost.controller if snap.ghost else NO_COMPARISON
        self.comparison = gui.add_dropdown(
            "Compare with", (NO_COMPARISON, *CONTROLLER_NAMES), initial_value=ghost,
            hint="A second controller in lock-step from the same start and disturbances "
                 "(dashed in plots, purple in 3D); changing it restarts both runs")
        on_client_value(self.comparison, self._on_comparison)

    def _build_mpc(self, gui: viser.GuiApi, cfg: RunConfig) -> None:
        self._bind(slider(gui, "Np", "mpc.np", cfg, step=1))
        self._bind(slider(gui, "Nc", "mpc.nc", cfg, step=1))
        self._build_tuned(gui, cfg, "MPC", [(f"Q {name}", f"mpc.q[{i}]", 1.0, 6)
                                     for i, name in enumerate(POSE_LABELS)]
                          + [(f"R {name}", f"mpc.r[{i}]", 0.1, 9)
                             for i, name in enumerate(DOF_LABELS)])

    def _build_smc(self, gui: viser.GuiApi, cfg: RunConfig) -> None:
        self._build_tuned(gui, cfg, "SMC", [(f"{label} {dof}", f"smc.{field}[{i}]", step, 4)
                                     for field, label, step in (("lam", "Lambda", 0.1),
                                                                ("k", "K", 10.0),
                                                                ("gamma", "Gamma", 1.0))
                                     for i, dof in enumerate(DOF_LABELS)])

    def _build_limits(self, gui: viser.GuiApi, cfg: RunConfig) -> None:
        self._build_tuned(gui, cfg, "Limits", [
            (f"{d}{dof} {end}", f"limits.{d}nu_{end}[{i}]", step, 4)
            for d, step in (("", 0.05), ("d", 0.01)) for i, dof in enumerate(DOF_LABELS)
            for end in ("min", "max")])

    def _build_tuned(self, gui: viser.GuiApi, cfg: RunConfig, group: str,
                     fields: list[tuple[str, str, float, int]]) -> None:
        """A slider per field (its typical range, log where it spans decades), then the
        exact values as number boxes (``label =``) in a folder of their own."""
        for label, path, _, _ in fields:
            self._bind(tuned_slider(gui, label, path, cfg))
        with gui.add_folder(f"{group} exact values", expand_by_default=False):
            for label, path, step, precision in fields:
                self._bind(number(gui, f"{label} =", path, cfg, step=step,
                                  precision=precision))

    def _build_plant(self, gui: viser.GuiApi, cfg: RunConfig) -> None:
        self.vehicle = gui.add_dropdown(
            "Vehicle", (*shipped_vehicles(), CUSTOM_VEHICLE), initial_value=vehicle_choice(cfg),
            hint="A shipped vehicle's data and thrusters (docs/plant.md); choosing one restarts "
                 "the run with the gains as they are")
        on_client_value(self.vehicle, self._on_vehicle)
        self._bind(dropdown(gui, "Plant model", "plant.model", cfg))
        for i, axis in enumerate(("x", "y", "z")):
            self._bind(slider(gui, f"Current {axis} (m/s)", f"disturbance.current[{i}]", cfg,
                              step=0.05))
        self._bind(slider(gui, "Mass mismatch", "disturbance.mass_mismatch", cfg, step=0.01))
        self._bind(slider(gui, "Damping mismatch", "disturbance.damping_mismatch", cfg,
                          step=0.01))
        self._bind(checkbox(gui, "Thrust saturation", "thrusters.saturate", cfg))

    def _build_faults(self, cfg: RunConfig) -> None:
        """Thruster health, one slider per thruster of ``cfg``'s vehicle (live: applied at the
        next control step, like every edit), a quick fault, whether the allocation knows, and
        the allocation method (a rebuild). Built again when the vehicle's thrusters change."""
        gui = self.server.gui
        self.thruster_names = tuple(u.name for u in cfg.units)
        with self.faults_folder:
            self._fault_bindings = [
                self._bind(slider(gui, f"{name} efficiency", f"faults.efficiency[{i}]", cfg,
                                  step=0.05)) for i, name in enumerate(self.thruster_names)]
            self.fail_choice = gui.add_dropdown("Fail thruster", self.thruster_names,
                                                initial_value=self.thruster_names[0],
                                                hint="The thruster the button below kills")
            self.fail = gui.add_button("Fail it now", icon=viser.Icon.BOLT_OFF,
                                       hint="Set the chosen thruster's efficiency to 0 from the "
                                            "next control step on (its slider above brings it "
                                            "back)")
            self._on_click(self.fail, self._fail_thruster)
            self._fault_bindings += [
                self._bind(checkbox(gui, "Allocation knows faults", "faults.aware", cfg)),
                self._bind(dropdown(gui, "Allocation", "thrusters.allocation", cfg))]

    def _rebuild_faults(self, cfg: RunConfig) -> None:
        """Another vehicle runs: its thrusters' controls replace the old ones (render thread)."""
        with self._lock:
            gone = {id(b) for b in self._fault_bindings}
            self.bindings = [b for b in self.bindings if id(b) not in gone]
            for b in self._fault_bindings:
                self._edits.pop(b.key, None)
                self._rejected.pop(b.key, None)
        for b in self._fault_bindings:
            b.handle.remove()
        self.fail_choice.remove()
        self.fail.remove()
        self._build_faults(cfg)

    def _build_config(self, gui: viser.GuiApi) -> None:
        self.export = gui.add_button("Export config", icon=viser.Icon.DOWNLOAD,
                                     hint="Download the running config as JSON (re-runnable "
                                          "with python -m uuv_dash run FILE)")
        self._on_click(self.export, self._on_export)
        self.upload = gui.add_upload_button("Import config", icon=viser.Icon.UPLOAD,
                                            mime_type="application/json",
                                            hint="Load a config JSON (max 1 MB); restarts the run")
        self.upload.on_upload(self._on_upload)

    @staticmethod
    def _speed_label(speed: float | None) -> str:
        return next(k for k, v in SPEED_LABELS.items() if v == speed)

    # --- callbacks (viser's event loop, widgets.on_client_value: record or queue only) ---------

    def _record(self, binding: Binding, client: viser.ClientHandle | None, value: Any) -> None:
        """A page sent ``value`` for ``binding``'s widget (viser's event loop)."""
        if client is None:  # our own programmatic write
            return
        with self._lock:
            first = binding.key not in self._edits
            self._edits[binding.key] = _Edit(binding, client, time.monotonic(), value)
        if first and binding.throttled and self.on_edit is not None:
            self.on_edit()  # a slider's first value is due now; the rest wait their period

    def _on_loop(self, value: bool, client: viser.ClientHandle) -> None:
        self.runner.set_loop(bool(value))

    def _on_speed(self, value: str, client: viser.ClientHandle) -> None:
        self.runner.set_speed(SPEED_LABELS[value])

    def _on_comparison(self, value: str, client: viser.ClientHandle) -> None:
        self.runner.set_comparison(None if value == NO_COMPARISON else value)

    def _fail_thruster(self, client: viser.ClientHandle | None) -> None:
        if client is None:
            return
        if self.fail_choice.value not in self.thruster_names:
            return  # the vehicle changed under the click
        i = self.thruster_names.index(self.fail_choice.value)
        try:  # through the runner like any edit: the simulation thread applies it
            self.runner.propose({f"faults.efficiency[{i}]": 0.0})
        except ConfigError as err:
            notify(client, "Fault not applied", str(err), "error")

    def _on_vehicle(self, name: str, client: viser.ClientHandle) -> None:
        """The vehicle choice: that shipped vehicle's data and thrusters (a restart). A roll and
        pitch hold its thrusters cannot make is switched off, and the user told."""
        if name == CUSTOM_VEHICLE:
            return
        if name == vehicle_choice(self.runner.latest_config()):
            return  # the render loop's echo of what runs
        change: dict[str, Any] = {"vehicle": {"name": name}}
        try:
            self.runner.propose(change)
        except ConfigError as err:
            if err.path != "plant.attitude_kp":
                notify(client, "Vehicle not changed", str(err), "error")
                with self._lock:
                    self._reverts.add("vehicle")
                return
            self.runner.propose(change | {"plant.attitude_kp": [0.0, 0.0],
                                          "plant.attitude_kd": [0.0, 0.0]})
            notify(client, "Roll and pitch hold off",
                   f"{name}'s thrusters make no roll or pitch moment to hold them with.")

    def _on_preset_choice(self, name: str, client: viser.ClientHandle) -> None:
        """The dropdown: load a preset other than the running one. A page echoes the value the
        render loop mirrors into the dropdown (after any load, a trial's included); taking
        that echo for a choice would reload the preset over the config just loaded. Loading
        the running preset again is the ``Reload preset`` button's job."""
        if name != self.runner.snapshot().preset:
            self._load_preset(client, name)

    def _load_preset(self, client: viser.ClientHandle | None, name: str | None = None) -> None:
        """Load preset ``name`` (the dropdown's choice; the ``Reload preset`` button: the
        dropdown's value)."""
        if client is None:
            return
        name = self.preset.value if name is None else name
        if name == UPLOADED:  # not a file: show what is really running
            with self._lock:
                self._reverts.add("preset")
            return
        try:
            cfg = load_preset(name, self.presets_dir)
        except ConfigError as err:
            notify(client, "Preset not loaded", str(err), "error")
            with self._lock:
                self._reverts.add("preset")
            return
        self.runner.load_config(cfg, preset=name)

    def _on_export(self, client: viser.ClientHandle | None) -> None:
        if client is None:
            return
        preset = self.runner.snapshot().preset
        data = files.export_bytes(self.runner.latest_config(), preset)
        client.send_file_download(files.export_name(preset), data, save_immediately=True)

    def _on_upload(self, event: viser.GuiEvent) -> None:
        if event.client is None:
            return
        upload = self.upload.value
        try:
            cfg = files.import_bytes(upload.content)
        except ConfigError as err:
            notify(event.client, f"Import rejected: {upload.name}", str(err), "error")
            return
        self.runner.load_config(cfg, preset=cfg.meta.preset or UPLOADED)
        notify(event.client, "Config imported", f"{upload.name}: the run restarted with it.")

    # --- render thread ---------------------------------------------------------------------------

    def tick(self, snap: Snapshot, now: float | None = None) -> None:
        """Commit settled edits, revert rejected ones, show config changes (render thread)."""
        now = time.monotonic() if now is None else now
        with self._lock:
            settled = [e for e in self._edits.values() if self._due(e, now)]
            for e in settled:
                del self._edits[e.binding.key]
            in_flight = set(self._edits)
            reverts, self._reverts = self._reverts, set()
        for edit in sorted(settled, key=lambda e: e.stamp):
            self._commit(edit, now)
        for key, (edit, err, stamp) in list(self._rejected.items()):
            if key in in_flight:  # typed on: the newer value stands or falls on its own
                del self._rejected[key]
            elif now - stamp >= self.revert_s:
                del self._rejected[key]
                notify(edit.client, "Change rejected", str(err), "error")
                reverts.add(key)
        in_flight |= set(self._rejected)  # not overwritten while its revert waits
        cfg = self.runner.latest_config()
        if tuple(u.name for u in cfg.units) != self.thruster_names:
            self._rebuild_faults(cfg)  # another vehicle: its own thrusters' controls
        if cfg is not self._shown_cfg or "vehicle" in reverts:
            self.vehicle.value = vehicle_choice(cfg)
        if cfg is not self._shown_cfg or reverts:
            for b in self.bindings:
                if b.key not in in_flight and (cfg is not self._shown_cfg or b.key in reverts):
                    b.show(cfg)
            self._shown_cfg = cfg
        # Mirror runner state only when it changes, so a choice the runner has not applied yet
        # is not flipped back in the meantime.
        state = (snap.speed, snap.ghost.controller if snap.ghost else NO_COMPARISON, snap.preset,
                 snap.run_id, snap.loop)
        if state != self._shown_state or "preset" in reverts:
            self._shown_state = state
            self._show_run_state(snap)

    def _due(self, edit: _Edit, now: float) -> bool:
        """A slider's value goes out at once, then at most every ``throttle_s`` while it
        moves (the newest value each time, so the last one of a drag is always applied); a
        typed value once it has been quiet for ``settle_s`` (a box sends every keystroke)."""
        if not edit.binding.throttled:
            return now - edit.stamp >= self.settle_s
        return now - self._committed.get(edit.binding.key, -math.inf) >= self.throttle_s

    def _commit(self, edit: _Edit, now: float) -> None:
        self._rejected.pop(edit.binding.key, None)  # a newer value: its own verdict
        if edit.binding.throttled:
            self._committed[edit.binding.key] = now
        self.proposals += 1
        try:
            self.runner.propose(edit.binding.proposal(edit.value))
        except ConfigError as err:
            self._rejected[edit.binding.key] = (edit, err, now)

    def _show_run_state(self, snap: Snapshot) -> None:
        """Dropdowns that mirror runner state (speed, comparison, preset)."""
        self.speed.value = self._speed_label(snap.speed)
        self.loop.value = snap.loop
        self.comparison.value = snap.ghost.controller if snap.ghost else NO_COMPARISON
        options = self.preset.options
        self.preset.value = snap.preset if snap.preset in options else UPLOADED


def vehicle_choice(cfg: RunConfig) -> str:
    """The vehicle choice's entry for ``cfg``: the shipped vehicle whose data it holds, else
    :data:`CUSTOM_VEHICLE` (an imported vehicle, or a shipped one with edited data)."""
    name = cfg.vehicle.name or "falcon"
    if name not in shipped_vehicles():
        return CUSTOM_VEHICLE
    try:
        shipped = with_values(cfg, {"vehicle": {"name": name}})
    except ConfigError:  # e.g. a hold the shipped thrusters cannot make: not that vehicle
        return CUSTOM_VEHICLE
    same = shipped.vehicle == cfg.vehicle and shipped.units == cfg.units
    return name if same else CUSTOM_VEHICLE
