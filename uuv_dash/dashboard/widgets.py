"""Config-bound widgets: each GUI input is tied to one or two dotted config paths.

Ranges, units and hints come from the config's field metadata (``config.path_meta``), so a
widget can only propose values of the field's own range. A :class:`Binding` converts between
the widget's value and ``{path: value}`` proposals.
"""

from __future__ import annotations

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
    return Binding((path,), handle, cast)


def number(gui: viser.GuiApi, label: str, path: str, cfg: RunConfig, step: float,
           precision: int | None = None) -> Binding:
    """A number input bounded by the field's range (for weights spanning decades)."""
    meta = path_meta(path)
    handle = gui.add_number(label, float(get_path(cfg, path)), min=meta["lo"], max=meta["hi"],
                            step=step, hint=_hint(path))
    if precision is not None:
        handle.precision = precision
    return Binding((path,), handle, float)


def pair(gui: viser.GuiApi, label: str, lo_path: str, hi_path: str, cfg: RunConfig,
         step: float) -> Binding:
    """A (min, max) pair input editing two fields at once."""
    meta = path_meta(lo_path)
    handle = gui.add_vector2(label, (float(get_path(cfg, lo_path)),
                                     float(get_path(cfg, hi_path))),
                             min=(meta["lo"], meta["lo"]), max=(meta["hi"], meta["hi"]),
                             step=step, hint=f"{lo_path}, {hi_path} [{meta.get('unit', '')}]")
    return Binding((lo_path, hi_path), handle, float)


def dropdown(gui: viser.GuiApi, label: str, path: str, cfg: RunConfig) -> Binding:
    """A dropdown of the field's choices."""
    meta = path_meta(path)
    handle = gui.add_dropdown(label, meta["choices"], initial_value=get_path(cfg, path),
                              hint=_hint(path))
    return Binding((path,), handle, str)


def checkbox(gui: viser.GuiApi, label: str, path: str, cfg: RunConfig) -> Binding:
    handle = gui.add_checkbox(label, bool(get_path(cfg, path)), hint=_hint(path))
    return Binding((path,), handle, bool)
