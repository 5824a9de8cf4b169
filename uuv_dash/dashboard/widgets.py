"""Config-bound widgets: each GUI input is tied to one or two dotted config paths.

Ranges, units and hints come from the config's field metadata (``config.path_meta``), so a
widget can only propose values of the field's own range. A :class:`Binding` converts between
the widget's value and ``{path: value}`` proposals.
"""

from __future__ import annotations

import concurrent.futures
import math
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import viser

from uuv_dash.config import RunConfig, get_path, path_meta


@dataclass
class Binding:
    """A widget and the config path(s) it edits (two paths: a (min, max) pair widget)."""

    paths: tuple[str, ...]
    handle: Any
    cast: type = float
    throttled: bool = False
    """A slider: committed while it moves, at most every ``Panels.throttle_s`` (else once
    the value has settled)."""

    @property
    def key(self) -> str:
        return self.paths[0]

    def read(self, cfg: RunConfig) -> Any:
        """The widget value that shows ``cfg``."""
        values = tuple(self.cast(get_path(cfg, p)) for p in self.paths)
        return values[0] if len(values) == 1 else values

    def proposal(self, value: Any) -> dict[str, Any]:
        """``{path: value}`` for a widget value."""
        if len(self.paths) == 1:
            return {self.paths[0]: self.cast(value)}
        return {p: self.cast(v) for p, v in zip(self.paths, value, strict=True)}

    def show(self, cfg: RunConfig) -> None:
        """Set the widget to ``cfg`` (fires its callbacks with ``client=None``, which we ignore)."""
        value = self.read(cfg)
        if self.handle.value != value:
            self.handle.value = value


_SLOW = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="widget-slow")
"""Runs the callbacks that may block (a file to write), one at a time in the pages' order."""


def on_client_value(handle: Any, callback: Callable[[Any, viser.ClientHandle], None],
                    slow: bool = False) -> None:
    """Call ``callback(value, client)`` for every value a page sends to the widget ``handle``,
    with the value that page sent; our own writes to the widget are not reported.

    viser applies a page's value to the widget on its event loop and runs a plain callback
    afterwards, from its thread pool; by then the render loop may have written the widget
    again (it mirrors the running config and state into the widgets), and a callback reading
    ``handle.value`` took that for the user's choice: a typed value was lost and the old one
    proposed again (docs/reliability.md, F21). A coroutine callback is awaited on the event
    loop as soon as the value has landed, so the value is read before any other thread can
    write the widget. ``callback`` runs there too, so it must only record or queue; a
    ``slow`` one (it may block: a file to write) gets the value read there and runs on a
    thread of its own, one call at a time."""
    def call(value: Any, client: viser.ClientHandle) -> None:
        try:
            callback(value, client)
        except Exception:  # one bad callback must not stop the page's other messages
            traceback.print_exc()

    async def landed(event: viser.GuiEvent) -> None:
        if event.client is None:  # our own write
            return
        if slow:
            _SLOW.submit(call, handle.value, event.client)
        else:
            call(handle.value, event.client)

    handle.on_update(landed)


def _hint(dotted: str, extra: str = "") -> str | None:
    meta = path_meta(dotted)
    text = " ".join(x for x in (meta.get("help", ""), f"[{meta['unit']}]" if meta.get("unit")
                                else "", extra) if x)
    return f"{dotted}: {text}" if text else dotted


def slider(gui: viser.GuiApi, label: str, path: str, cfg: RunConfig, step: float,
           lo: float | None = None, hi: float | None = None) -> Binding:
    """A slider over the field's range (or a narrower ``lo``..``hi`` inside it)."""
    meta = path_meta(path)
    cast = int if meta["type"] is int else float
    lo = meta["lo"] if lo is None else lo
    hi = meta["hi"] if hi is None else hi
    value = cast(get_path(cfg, path))
    lo_, hi_ = cast(min(lo, value)), cast(max(hi, value))  # an imported value may be outside
    handle = gui.add_slider(label, min=lo_, max=hi_, step=cast(step), initial_value=value,
                            hint=_hint(path))
    return Binding((path,), handle, cast, throttled=True)


def number(gui: viser.GuiApi, label: str, path: str, cfg: RunConfig, step: float,
           precision: int | None = None) -> Binding:
    """A number input bounded by the field's range (for weights spanning decades)."""
    meta = path_meta(path)
    handle = gui.add_number(label, float(get_path(cfg, path)), min=meta["lo"], max=meta["hi"],
                            step=step, hint=_hint(path))
    if precision is not None:
        handle.precision = precision
    return Binding((path,), handle, float)


def dropdown(gui: viser.GuiApi, label: str, path: str, cfg: RunConfig) -> Binding:
    """A dropdown of the field's choices."""
    meta = path_meta(path)
    handle = gui.add_dropdown(label, meta["choices"], initial_value=get_path(cfg, path),
                              hint=_hint(path))
    return Binding((path,), handle, str)


def checkbox(gui: viser.GuiApi, label: str, path: str, cfg: RunConfig) -> Binding:
    handle = gui.add_checkbox(label, bool(get_path(cfg, path)), hint=_hint(path))
    return Binding((path,), handle, bool)


@dataclass
class Mapped(Binding):
    """A slider over a field's typical range, linear or logarithmic (``log``: the slider's value
    is log10 of the field's). A value beyond the slider's ends (an imported config) widens the
    slider to show it; it is never clipped."""

    log: bool = False
    digits: int = 4
    """Significant digits of a value proposed from a log slider's position."""

    def to_position(self, value: float) -> float:
        if not self.log:
            return float(value)
        return math.log10(value) if value > 0 else float(self.handle.min)

    def from_position(self, position: float) -> float:
        if not self.log:
            return float(position)
        return float(f"{10.0 ** float(position):.{self.digits}g}")

    def read(self, cfg: RunConfig) -> Any:
        return self.to_position(float(get_path(cfg, self.paths[0])))

    def proposal(self, value: Any) -> dict[str, Any]:
        return {self.paths[0]: self.from_position(value)}

    def show(self, cfg: RunConfig) -> None:
        position = self.read(cfg)
        if position < self.handle.min:
            self.handle.min = position
        if position > self.handle.max:
            self.handle.max = position
        # Compared as field values: a log slider's position proposes a rounded value whose
        # log10 is not that position, and moving the thumb to it would fight the user's drag
        # (and would replace the last value the page sent with a nearby one).
        if self.from_position(self.handle.value) != float(get_path(cfg, self.paths[0])):
            self.handle.value = position


def typical(path: str) -> tuple[float, float, bool]:
    """(lo, hi, log) of a field's slider: its ``typical`` range where the schema gives one
    (the validation range is often far too wide to slide through), else its validation range;
    logarithmic where the field says ``log`` and the range is positive."""
    meta = path_meta(path)
    lo, hi = meta.get("typical") or (meta["lo"], meta["hi"])
    return float(lo), float(hi), bool(meta.get("log")) and lo > 0


def _nice_step(span: float, n: int = 200) -> float:
    """A 1-2-5 step giving about ``n`` steps over ``span``."""
    raw = span / n
    base = 10.0 ** math.floor(math.log10(raw))
    return next(m * base for m in (1.0, 2.0, 5.0, 10.0) if m * base >= raw)


def _label(x: float) -> str:
    return f"{x:g}"


def tuned_slider(gui: viser.GuiApi, label: str, path: str, cfg: RunConfig) -> Mapped:
    """A slider over the field's typical range (:func:`typical`), with the ends labelled in the
    field's own units (decades for a log slider). Pair it with :func:`number` for the exact
    value."""
    lo, hi, log = typical(path)
    value = float(get_path(cfg, path))
    if log:
        p_lo, p_hi, step = math.log10(lo), math.log10(hi), 0.01
        decades = range(math.ceil(p_lo), math.floor(p_hi) + 1)
        marks: tuple[Any, ...] = tuple((float(d), _label(10.0 ** d)) for d in decades)
        position = math.log10(value) if value > 0 else p_lo
        extra = "slider: log10 of the value (marks in the field's units)"
    else:
        p_lo, p_hi, step = lo, hi, _nice_step(hi - lo)
        marks = ((lo, _label(lo)), (hi, _label(hi)))
        position = value
        extra = "slider over the typical range"
    p_lo, p_hi = min(p_lo, position), max(p_hi, position)  # an imported value may be outside
    handle = gui.add_slider(f"{label} (log)" if log else label, min=p_lo, max=p_hi, step=step,
                            initial_value=position, marks=marks,
                            hint=_hint(path, f"{extra}; exact value: '{label} ='"))
    return Mapped((path,), handle, float, throttled=True, log=log)
