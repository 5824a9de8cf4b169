"""The plot fast path (uuv_dash/dashboard/stream.py): the JSON it sends is a figure plotly
accepts, equal trace for trace to the old path's (a refilled ``go.Figure`` serialised by plotly),
through a sequence of snapshots; overlays come and go; arrays are typed arrays."""

from __future__ import annotations

import base64
import json
from typing import Any

import numpy as np
import plotly.graph_objects as go
import plotly.io as pio
import pytest
from test_dashboard_plots import run_view, snapshot

from uuv_dash.dashboard import plots
from uuv_dash.dashboard.stream import LivePlot, PlotStream, encode

DTYPES = {"f4": np.float32, "f8": np.float64, "i4": np.int32, "u1": np.uint8}


def decoded(obj: Any) -> Any:
    """``obj`` (plotly JSON) with every typed array decoded to a plain list."""
    if isinstance(obj, dict):
        if "bdata" in obj:
            values = np.frombuffer(base64.b64decode(obj["bdata"]), DTYPES[obj["dtype"]])
            if "shape" in obj:
                values = values.reshape([int(n) for n in obj["shape"].split(",")])
            return values.tolist()
        return {k: decoded(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [decoded(v) for v in obj]
    return obj


def accepted(figure_json: str) -> dict[str, Any]:
    """Validate with plotly (every property of every trace) and return the plain figure."""
    fig = pio.from_json(figure_json)
    assert isinstance(fig, go.Figure)
    return decoded(json.loads(figure_json))


SEQUENCE = [
    snapshot(),
    snapshot(ghost=run_view("backstepping", scale=30.0)),  # a comparison appears
    snapshot(ghost=run_view("pid", n=20)),
    snapshot(main=run_view(n=7)),  # it disappears; the window shrinks
    snapshot(main=run_view(n=0)),  # before the first step
    snapshot(ghost=run_view("pid")),
]


@pytest.mark.parametrize("key", list(plots.PLOTS))
def test_stream_equals_the_refilled_figure_through_a_sequence(key: str) -> None:
    new, frame = plots.PLOTS[key]
    old, stream = new(), PlotStream(new(), config={"displayModeBar": False})
    for i, snap in enumerate(SEQUENCE):
        f = frame(snap)
        sent = accepted(stream.update(f.traces, layout=f.layout))
        expected = decoded(json.loads(plots.fill(old, f).to_json()))
        assert len(sent["data"]) == len(expected["data"]), (key, i)
        for j, (got, want) in enumerate(zip(sent["data"], expected["data"], strict=True)):
            # A plain uid of the stream's own: plotly.js builds CSS selectors from uids.
            assert got.pop("uid") == f"trace{j + 1}"
            assert got == want, (key, i, want.get("name"))  # x, y, names, colours, styles
        assert sent["layout"] == expected["layout"], (key, i)
        assert sent["config"] == {"displayModeBar": False}


def trace_of(figure: dict[str, Any], stream: PlotStream, key: str) -> dict[str, Any]:
    return figure["data"][stream.keys.index(key)]


def test_stream_carries_the_snapshot_as_float32_typed_arrays() -> None:
    snap = snapshot(ghost=run_view("pid"))
    stream = PlotStream(plots.new_thrust())
    raw = json.loads(stream.update(plots.thrust_frame(snap).traces))
    assert raw["data"][2]["y"]["dtype"] == "f4"
    sent = decoded(raw)
    t3 = trace_of(sent, stream, "T3")
    np.testing.assert_array_equal(t3["y"], snap.main.thrust[:, 2].astype(np.float32))
    np.testing.assert_array_equal(t3["x"], snap.main.t.astype(np.float32))
    assert t3["line"]["color"] == plots.THRUSTER_COLORS[2] and t3["name"] == "T3"
    ghost = trace_of(sent, stream, "ghost T1")
    assert ghost["visible"] is True and ghost["name"] == "T1 (pid)"
    assert ghost["line"]["dash"] == "dash"
    bar = trace_of(sent, stream, "demand now")
    assert bar["x"] == list(plots.THRUSTERS) and bar["type"] == "bar"
    assert bar["marker"]["color"][3] == "rgb(220,30,30)"


def test_untouched_traces_keep_their_last_data() -> None:
    stream = PlotStream(plots.new_error())
    stream.update(plots.error_frame(snapshot()).traces)
    before = stream.trace("e_y")
    stream.update({"e_x": {"x": np.arange(3.0), "y": np.ones(3)}})
    assert stream.trace("e_y") == before
    assert decoded(stream.trace("e_x")["y"]) == [1.0, 1.0, 1.0]


def test_overlays_are_added_and_removed() -> None:
    stream = PlotStream(plots.new_error())
    t = np.linspace(0.0, 1.0, 5)
    stream.add_trace("preview e_x", go.Scatter(name="preview", mode="lines",
                                               line={"dash": "dash", "color": "#888"}),
                     data={"x": t, "y": 2 * t}, before="e_x")
    stream.add_trace("baseline", {"name": "baseline", "mode": "lines", "xaxis": "x2",
                                  "yaxis": "y2", "line": {"color": "grey"}})
    assert stream.keys[0] == "preview e_x" and stream.keys[-1] == "baseline"
    sent = accepted(stream.json())
    preview = sent["data"][0]
    assert preview["line"] == {"dash": "dash", "color": "#888"}
    np.testing.assert_allclose(preview["y"], 2 * t, rtol=1e-6)
    assert sent["data"][-1]["type"] == "scatter" and sent["data"][-1]["yaxis"] == "y2"
    stream.remove_trace("baseline")
    stream.update({"preview e_x": {"visible": False}})
    sent = accepted(stream.json())
    assert [t["name"] for t in sent["data"]][:2] == ["preview", "e_x"]
    assert len(sent["data"]) == 9 and "baseline" not in stream.keys
    # uids follow the trace, never reused: plotly.js can tell which trace went away
    assert [t["uid"] for t in sent["data"]][:2] == ["trace9", "trace1"]
    assert sent["data"][0]["visible"] is False
    with pytest.raises(ValueError, match="already"):
        stream.add_trace("e_x", {"name": "again"})
    with pytest.raises(KeyError, match="no trace 'nope'"):
        stream.update({"nope": {"y": t}})
    with pytest.raises(KeyError, match="no trace 'nope'"):
        stream.remove_trace("nope")


def test_heatmap_z_is_sent_with_its_shape() -> None:
    z = np.arange(12.0).reshape(3, 4)
    stream = PlotStream(go.Figure(go.Heatmap(uid="active", colorscale="Reds")))
    raw = json.loads(stream.update({"active": {"z": z, "x": ["u", "v", "w", "r"],
                                               "y": np.arange(3)}}))
    assert raw["data"][0]["z"]["shape"] == "3, 4" and raw["data"][0]["z"]["dtype"] == "f4"
    assert raw["data"][0]["y"]["dtype"] == "i4"  # int64 narrowed, as plotly.py does
    sent = accepted(json.dumps(raw))
    assert sent["data"][0]["z"] == z.tolist() and sent["data"][0]["x"] == ["u", "v", "w", "r"]


def test_encode_keeps_lists_and_empties_and_nan_in_layout_becomes_null() -> None:
    assert encode(["a", "b"]) == ["a", "b"] and encode(np.array([])) == []
    assert encode(np.array(["a"])) == ["a"]
    assert encode({"color": np.array([1.0])})["color"]["dtype"] == "f4"
    stream = PlotStream(plots.new_error())
    doc = json.loads(stream.update(layout={"yaxis": {"range": [float("nan"), 1.0]}}))
    assert doc["layout"]["yaxis"]["range"] == [None, 1.0]
    assert doc["layout"]["yaxis"]["title"]["text"] == "position (m)"  # merged, not replaced
    doc = json.loads(stream.update(layout={"yaxis": {"range": [np.float32(-2), np.int64(3)]},
                                           "xaxis": {"tickvals": np.array([0.5, np.inf])}}))
    assert doc["layout"]["yaxis"]["range"] == [-2.0, 3]
    assert doc["layout"]["xaxis"]["tickvals"] == [0.5, None]


def test_live_plot_puts_the_stream_json_on_the_viser_handle() -> None:
    import viser

    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        live = LivePlot(server.gui, plots.new_jump(), aspect=0.8)
        f = plots.jump_frame(snapshot())
        live.update(f.traces, layout=f.layout)
        assert live.handle._plotly_json_str == live.stream.json()
        accepted(live.handle._plotly_json_str)
        live.remove_trace("ghost u jump")
        assert "ghost u jump" not in live.handle._plotly_json_str
    finally:
        server.stop()


def test_unknown_plot_path_is_rejected_by_name() -> None:
    from uuv_dash.config import RunConfig
    from uuv_dash.dashboard.server import Dashboard

    with pytest.raises(ValueError, match="plot_path must be one of uplot, stream, figure"):
        Dashboard(RunConfig(), port=0, plot_path="svg")


def test_the_render_loop_refreshes_every_plot_together_in_one_atomic_batch() -> None:
    """At plot_hz every live plot is refreshed in the same render-loop turn, inside one
    ``server.atomic()`` block (one message batch: a browser draws them all in one frame), and
    the next refresh is one period later; turns in between refresh none."""
    from contextlib import contextmanager

    from support import poll

    from uuv_dash.config import RunConfig
    from uuv_dash.dashboard.server import PLOTS, Dashboard

    dash = Dashboard(RunConfig(), port=0, playing=False, plot_path="stream")
    dash.runner.start()  # no render loop: the test turns it by hand
    try:
        poll("a first snapshot", lambda: dash.runner.snapshot().seq >= 0)
        atomic, depth, refreshed = dash.server.atomic, [0], []

        @contextmanager
        def counted():
            depth[0] += 1
            with atomic():
                yield
            depth[0] -= 1

        refresh = dash._refresh_plot
        dash.server.atomic = counted  # type: ignore[method-assign]
        dash._refresh_plot = lambda key, s: (refreshed.append((key, depth[0])),  # type: ignore
                                             refresh(key, s))
        dash.server.get_clients = lambda: {0: object()}  # type: ignore[method-assign]
        dash._frame_cameras = lambda s: None  # type: ignore[method-assign]
        dash._next_plot, dash._last_status = 100.0, 100.0
        dash._tick(100.0)
        assert refreshed == [(key, 1) for key in PLOTS]  # all five, each inside the block
        assert all(dash._plot_seq[key] == dash.runner.snapshot().seq for key in PLOTS)
        assert dash._next_plot == pytest.approx(100.0 + dash.plot_period)
        refreshed.clear()
        dash._tick(100.0 + 0.5 * dash.plot_period)
        assert refreshed == []
        dash._tick(100.0 + dash.plot_period)
        assert [key for key, _ in refreshed] == list(PLOTS)
    finally:
        dash.stop()
