"""Cheap streaming of plotly figures: styling serialised once, each update carries only data.

Assigning a ``go.Figure`` to viser's plot handle validates and serialises the whole figure on
every refresh (``to_dict``, the validators, ``to_json``): milliseconds per plot, most of the
dashboard server's CPU at 5 Hz. Here a figure is built once with plotly (so its styling *is*
validated, once) and taken apart into its layout and one style dict per trace; an update then
writes only the changed traces' data, as plotly.js typed arrays
(``{"dtype": "f4", "bdata": <base64>}``, the form plotly.py itself emits, decoded natively by
plotly.js >= 2.28), and the figure JSON is assembled from pre-serialised pieces.

viser's client hands each new JSON to ``Plotly.react``. The layout and config stay identical
between updates, so plotly.js never rebuilds the plot from scratch (a changed config would);
it does redraw the plot's traces and axes on every data change (its ``react`` treats any data
change as a replot), which is the browser's cost per update, however few points change.
Adding or removing a trace costs the same.

    stream = PlotStream(fig)                        # fig: a go.Figure, trace uids as keys
    stream.update({"T1": {"x": t, "y": thrust[:, 0]}}, layout={"yaxis": {"range": [-2, 2]}})
    stream.add_trace("preview", go.Scatter(line={"dash": "dash"}), data={"x": t, "y": y})
    stream.remove_trace("baseline")
    send(handle, stream.json())                     # or LivePlot, which does both

A trace's key is its ``uid`` (else its ``name``). Each trace is sent with a plain uid of its own
(``trace1``, ``trace2``, ... never reused), so that plotly.js matches traces across updates and
knows which one was removed.
"""

from __future__ import annotations

import base64
import json
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np
import plotly.graph_objects as go
from plotly.basedatatypes import BaseTraceType

if TYPE_CHECKING:
    import viser

Array = np.ndarray
TraceData = Mapping[str, Any]
"""Per-trace update: ``x``, ``y`` (and ``z`` for heatmaps) as numpy arrays or lists, plus any
other trace property (``name``, ``visible``, ``marker``, ...). Numeric arrays are sent as typed
arrays; lists (categories, colour strings) as they are. Keys persist until overwritten."""

_SHORT_DTYPES = {np.dtype(name): code for name, code in (
    ("float32", "f4"), ("float64", "f8"), ("int8", "i1"), ("uint8", "u1"), ("int16", "i2"),
    ("uint16", "u2"), ("int32", "i4"), ("uint32", "u4"))}
_NARROW = {np.dtype(np.float64): np.float32, np.dtype(np.int64): np.int32}


def _typed(values: Array) -> tuple[Any, str] | None:
    """(spec, its JSON) of a numeric ndarray as a plotly.js typed array; None if not numeric.

    The JSON is written directly (a base64 string needs no escaping): this is the hot path.
    """
    narrow = _NARROW.get(values.dtype)
    if narrow is not None:
        values = values.astype(narrow)
    code = _SHORT_DTYPES.get(values.dtype)
    if code is None:
        return None
    if values.size == 0:
        return [], "[]"
    bdata = base64.b64encode(np.ascontiguousarray(values)).decode("ascii")
    if values.ndim > 1:
        shape = ", ".join(str(n) for n in values.shape)
        spec = {"dtype": code, "bdata": bdata, "shape": shape}
        return spec, f'{{"dtype":"{code}","bdata":"{bdata}","shape":"{shape}"}}'
    return {"dtype": code, "bdata": bdata}, f'{{"dtype":"{code}","bdata":"{bdata}"}}'


def encode(values: Any) -> Any:
    """A JSON-ready value: numeric ndarrays become plotly.js typed-array specs.

    float64 arrays are sent as float32 (half the bytes; screen precision), int64 as int32;
    2-D arrays carry ``shape`` (heatmap ``z``); empty arrays become ``[]``, as plotly.py sends
    them. Dicts are encoded value by value; other values (lists of strings, numbers) pass.
    """
    if isinstance(values, np.ndarray):
        typed = _typed(values)
        return values.tolist() if typed is None else typed[0]
    if isinstance(values, Mapping):
        return {k: encode(v) for k, v in values.items()}
    return values


def _merge(into: dict[str, Any], patch: Mapping[str, Any]) -> None:
    """Deep-merge ``patch`` into ``into`` (dicts merge, everything else replaces)."""
    for key, value in patch.items():
        if isinstance(value, Mapping) and isinstance(into.get(key), dict):
            _merge(into[key], value)
        else:
            into[key] = dict(value) if isinstance(value, Mapping) else value


def _finite(obj: Any) -> Any:
    """``obj`` with NaN and infinities as None (JSON has no NaN; plotly draws a gap)."""
    if isinstance(obj, float):
        return obj if np.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_finite(v) for v in obj]
    return obj


def _plain(obj: Any) -> Any:
    """numpy scalars and arrays left in a layout patch or a property, as JSON values."""
    if isinstance(obj, np.generic | np.ndarray):
        return obj.tolist()
    raise TypeError(f"cannot send a {type(obj).__name__} to plotly.js: {obj!r}")


def _dumps(obj: Any) -> str:
    """Compact JSON; a non-finite number (rare: a NaN in a layout patch) is sent as null."""
    try:
        return json.dumps(obj, separators=(",", ":"), allow_nan=False, default=_plain)
    except ValueError:
        return json.dumps(_finite(json.loads(json.dumps(obj, default=_plain))),
                          separators=(",", ":"), allow_nan=False)


def _key_json(name: str) -> str:
    return f'"{name}":' if name.isidentifier() else _dumps(name) + ":"


class _Trace:
    """One trace: its properties (arrays as typed-array specs) and each one's JSON."""

    def __init__(self, props: dict[str, Any]) -> None:
        self.props = props
        self.parts = {name: _key_json(name) + _dumps(value) for name, value in props.items()}
        self.json = "{" + ",".join(self.parts.values()) + "}"

    def set(self, props: TraceData, memo: dict[int, Any]) -> None:
        """Write ``props``; ``memo`` (id -> encoding) encodes an array shared by several traces
        of one update (the time axis) once."""
        for name, value in props.items():
            typed = None
            if isinstance(value, np.ndarray):
                typed = memo.get(id(value))
                if typed is None:
                    typed = memo[id(value)] = _typed(value)
            if typed is not None:
                self.props[name], js = typed
            elif isinstance(value, Mapping) and isinstance(self.props.get(name), dict):
                _merge(self.props[name], encode(value))  # marker.color, keeping marker.size
                js = _dumps(self.props[name])
            else:
                self.props[name] = encode(value)
                js = _dumps(self.props[name])
            self.parts[name] = _key_json(name) + js
        self.json = "{" + ",".join(self.parts.values()) + "}"


class PlotStream:
    """One figure's layout and trace styles, built once; data written per update.

    Args:
        fig: The figure with all its traces and styling (data may be empty); validated by
            plotly when it was built, never again here.
        config: plotly.js config merged into the figure JSON (e.g. ``{"displayModeBar": False}``).

    Not thread-safe: one thread (the render loop) owns a stream.
    """

    def __init__(self, fig: go.Figure, *, config: Mapping[str, Any] | None = None) -> None:
        # Once: plotly's own serialisation of the styling (uids kept: they are the keys).
        plain = json.loads(fig.to_json(remove_uids=False))
        self._traces: dict[str, _Trace] = {}
        self._uids = 0
        for trace in plain.get("data", []):
            self._insert(trace, before=None)
        layout = plain.get("layout", {})
        # The template is most of the layout's bytes and never changes: serialised once.
        self._template = _dumps(layout.pop("template", {}))
        self._layout: dict[str, Any] = layout
        self._layout_json = ""
        self._config = _dumps(dict(config or {}))

    # --- the traces ------------------------------------------------------------------------------

    @property
    def keys(self) -> tuple[str, ...]:
        """Trace keys in drawing order."""
        return tuple(self._traces)

    def _insert(self, props: dict[str, Any], before: str | None) -> None:
        key = str(props.get("uid") or props.get("name") or "")
        if not key:
            raise ValueError("a streamed trace needs a uid or a name (its key)")
        if key in self._traces:
            raise ValueError(f"trace key {key!r} is already in the figure")
        # plotly.js builds CSS selectors from uids (".cb" + uid on cleanup): a key such as
        # "+1 saturation" would throw there, so the wire uid is a plain one of our own.
        self._uids += 1
        props["uid"] = f"trace{self._uids}"
        trace = _Trace(props)
        if before is None:
            self._traces[key] = trace
            return
        if before not in self._traces:
            raise KeyError(f"no trace {before!r} to insert before")
        items = list(self._traces.items())
        at = list(self._traces).index(before)
        self._traces = dict([*items[:at], (key, trace), *items[at:]])

    def add_trace(self, key: str, trace: BaseTraceType | Mapping[str, Any], *,
                  data: TraceData | None = None, before: str | None = None) -> None:
        """Add a trace (e.g. a dashed preview) styled by ``trace`` (a plotly trace object,
        validated once here, or a plain dict of trace properties), with optional first data.

        ``before``: key of the trace to draw it under (default: on top). In the browser this
        costs what any update costs (one redraw of the plot); on the server, an overlay that
        comes and goes often can as well be added once and toggled with ``{"visible": ...}``.
        On a subplot, name its axes in the style (``xaxis="x2", yaxis="y2"``).
        """
        if isinstance(trace, Mapping):
            plain = json.loads(_dumps(encode(dict(trace))))
            plain.setdefault("type", "scatter")
        else:  # plotly's own serialisation, as for the figure's traces
            plain = json.loads(go.Figure(data=[trace]).to_json(remove_uids=False))["data"][0]
        plain["uid"] = key
        self._insert(plain, before)
        if data:
            self._traces[key].set(data, {})

    def remove_trace(self, key: str) -> None:
        """Drop the trace ``key`` (e.g. a baseline that is no longer wanted)."""
        self._get(key)
        del self._traces[key]

    def trace(self, key: str) -> dict[str, Any]:
        """The current properties of trace ``key`` (arrays as typed-array specs; a copy)."""
        return json.loads(self._get(key).json)

    def _get(self, key: str) -> _Trace:
        trace = self._traces.get(key)
        if trace is None:
            raise KeyError(f"no trace {key!r} in the figure (have {', '.join(self._traces)})")
        return trace

    # --- updates ---------------------------------------------------------------------------------

    def update(self, data: Mapping[str, TraceData] | None = None, *,
               layout: Mapping[str, Any] | None = None) -> str:
        """Write ``data`` (trace key -> properties) and a ``layout`` patch (deep-merged, e.g.
        ``{"yaxis": {"range": [-1, 1]}}``); traces not named keep their last data, and so does
        a trace that is hidden and stays hidden (``visible: False`` again). Returns the figure
        JSON (:meth:`json`)."""
        memo: dict[int, Any] = {}  # the arrays of ``data`` live until the end of the call
        for key, props in (data or {}).items():
            trace = self._get(key)
            if props.get("visible", True) is False and trace.props.get("visible") is False:
                continue  # hidden and staying hidden: nothing of it is drawn
            trace.set(props, memo)
        if layout:
            _merge(self._layout, layout)
            self._layout_json = ""
        return self.json()

    def json(self) -> str:
        """The whole figure as plotly JSON (``data``, ``layout``, ``config``)."""
        if not self._layout_json:
            rest = _dumps(self._layout)
            self._layout_json = ('{"template":' + self._template
                                 + ("," + rest[1:] if rest != "{}" else "}"))
        return ('{"data":[' + ",".join(t.json for t in self._traces.values())
                + '],"layout":' + self._layout_json + ',"config":' + self._config + "}")

    def figure(self) -> go.Figure:
        """The current figure as a validated ``go.Figure`` (slow; tests and reports)."""
        doc = json.loads(self.json())
        doc.pop("config", None)
        return go.Figure(doc)


def send(handle: viser.GuiPlotlyHandle, figure_json: str) -> None:
    """Show ``figure_json`` (plotly JSON with ``data``, ``layout``, ``config``) in ``handle``.

    The one place that relies on viser's internals: its ``figure`` setter ends by assigning the
    serialised figure to the ``_plotly_json_str`` prop, which queues one update message (and
    none if the string is unchanged); this assigns a string built here instead. The handle's
    ``figure`` attribute then still returns the figure it was created with.
    """
    handle._plotly_json_str = figure_json


class LivePlot:
    """A :class:`PlotStream` shown in a viser GUI plot; ``update`` sends at most one message.

    Args:
        gui: Where to add the plot (``server.gui``, inside the caller's folder/tab context).
        fig: The styled figure (see :class:`PlotStream`).
        aspect: Height / width of the plot in viser's panel.
        config: plotly.js config.
    """

    def __init__(self, gui: viser.GuiApi, fig: go.Figure, *, aspect: float = 0.6,
                 config: Mapping[str, Any] | None = None) -> None:
        self.stream = PlotStream(fig, config=config)
        # An empty figure: viser serialises what it is given once; the real one follows.
        self.handle = gui.add_plotly(go.Figure(), aspect=aspect)
        send(self.handle, self.stream.json())

    def update(self, data: Mapping[str, TraceData] | None = None, *,
               layout: Mapping[str, Any] | None = None) -> None:
        """:meth:`PlotStream.update`, then show the result."""
        send(self.handle, self.stream.update(data, layout=layout))

    def add_trace(self, key: str, trace: Any, *, data: TraceData | None = None,
                  before: str | None = None) -> None:
        """:meth:`PlotStream.add_trace`, then show the result."""
        self.stream.add_trace(key, trace, data=data, before=before)
        send(self.handle, self.stream.json())

    def remove_trace(self, key: str) -> None:
        """:meth:`PlotStream.remove_trace`, then show the result."""
        self.stream.remove_trace(key)
        send(self.handle, self.stream.json())

