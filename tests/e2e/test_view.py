"""The dashboard's view and tuning controls in real headless Chromium at 1500 x 950: the live
plots in view without scrolling, the camera framing the path after a preset switch (and left
alone otherwise); every slider the card names moves its field (the exported config changes), a
drag is coalesced into a bounded number of proposals with the last value applied and
previewed, an imported value beyond a slider's range survives.

As in test_browser.py: a fresh in-process dashboard per test, conditions polled, never a fixed
sleep; any page error fails the test.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from pagewatch import CHROMIUM
from support import extra, holds, poll
from test_browser import PRESETS, choose, choose_file, registered_page

from uuv_dash import config
from uuv_dash.config import get_path
from uuv_dash.dashboard import camera
from uuv_dash.dashboard.scene import to_display
from uuv_dash.presets import load_preset, preset_names

extra("playwright.sync_api")
pytestmark = [
    pytest.mark.e2e,
    pytest.mark.xdist_group("browser"),
    pytest.mark.skipif(not CHROMIUM.exists(), reason=f"no Chromium at {CHROMIUM}"),
]
WIDE = {"width": 1500, "height": 950}
POLYLINE_PRESETS = tuple(name for name in preset_names(PRESETS)
                         if load_preset(name, PRESETS).reference.kind == "waypoints")
"""The polyline presets the page offers (every shipped one, whatever its vehicle)."""
PLOT_RECT_JS = """(title) => {
  // A live plot's box on the page, found by its title (plotly's or uPlot's).
  for (const el of document.querySelectorAll('.js-plotly-plot, .uplot')) {
    const t = el.querySelector('.gtitle, .u-title');
    if (!t || !t.textContent.startsWith(title)) continue;
    const r = el.getBoundingClientRect();
    return {top: r.top, bottom: r.bottom, left: r.left, right: r.right,
            width: r.width, height: r.height};
  }
  return null;
}"""


CHART_JS = """(title) => {
  // The uPlot chart titled ``title``: per series after x, its samples and finite samples.
  const charts = Object.values((window.__viserTestpoints || {}).uplots || {});
  for (const {chart} of charts) {
    const t = chart.root.querySelector('.u-title');
    if (!t || t.textContent !== title) continue;
    return chart.data.slice(1).map(ys => ({n: ys.length,
      finite: Array.from(ys).filter(Number.isFinite).length,
      sum: Array.from(ys).filter(Number.isFinite).reduce((a, b) => a + b, 0)}));
  }
  return null;
}"""


def chart_lines(page: Any, dash: Any, title: str) -> dict[str, dict[str, Any]] | None:
    """The page's uPlot chart titled ``title``, by the labels of the dashboard's own chart
    spec (``Line.label``): label -> {n, finite, sum} as the page holds the data."""
    assert dash.charts is not None
    spec = next(c for c in dash.charts.charts if c.title == title)
    got = page.evaluate(CHART_JS, title)
    if got is None or len(got) != len(spec.lines) + 1:  # the lines, then the replay cursor
        return None
    return {line.label: data for line, data in zip(spec.lines, got[:-1], strict=True)}


@pytest.fixture
def page(contexts: Any, dash: Any) -> Any:
    # Watched for page errors from before its first navigation (tests/e2e/conftest.py).
    return registered_page(contexts, dash, viewport=WIDE, accept_downloads=True)


def client_camera(dash: Any) -> Any:
    return next(iter(dash.server.get_clients().values())).camera


def test_live_plots_are_in_view_without_scrolling(page: Any, dash: Any) -> None:
    for title in ("Normalised thrust", "Speed jump"):
        rect = poll(f"the {title} plot drawn",
                    lambda t=title: (r := page.evaluate(PLOT_RECT_JS, t)) and r["height"] > 100
                    and r)
        assert rect["top"] >= 0 and rect["bottom"] <= WIDE["height"], (title, rect)
        assert rect["left"] >= 0 and rect["right"] <= WIDE["width"], (title, rect)
    assert page.evaluate("() => window.scrollY") == 0


def framed(dash: Any, points: np.ndarray) -> bool:
    """The page's camera (as it reported it) looks at a point inside the path's box and shows
    all of the box."""
    cam = client_camera(dash)
    try:
        look_at, position = np.asarray(cam.look_at), np.asarray(cam.position)
        fov, aspect = float(cam.fov), float(cam.aspect)
    except (AssertionError, ZeroDivisionError):
        return False
    lo, hi = points.min(axis=0) - 1e-6, points.max(axis=0) + 1e-6
    return bool(np.all(lo <= look_at) and np.all(look_at <= hi)
                and camera.fits(camera.box_corners(points), position, look_at, fov, aspect))


@pytest.mark.parametrize("preset", POLYLINE_PRESETS)
def test_a_preset_switch_frames_the_whole_path(page: Any, dash: Any, preset: str) -> None:
    assert POLYLINE_PRESETS  # polyline, polyline-current-step, sharp-turn
    run_id = dash.runner.snapshot().run_id
    choose(page, "Preset", preset)
    snap = poll(f"the {preset} preset", lambda: (s := dash.runner.snapshot()).preset == preset
                and s.run_id > run_id and s)
    path = to_display(snap.reference_path)
    poll(f"the camera to frame the {preset} path", lambda: framed(dash, path))


def camera_at_rest(dash: Any, what: str) -> np.ndarray:
    """The page's camera position once its reports have stopped changing for a second.

    The camera eases into a pose it is given (the server's framing) and out of an orbit after
    the mouse is released, one step a frame, and the page reports every step. A drag that
    starts while the framing is still easing in is undone when the drag ends: the camera goes
    on to the framed pose (a starved page, whose frames come slowly, showed it)."""
    last = {"p": np.asarray(client_camera(dash).position).copy(), "at": time.monotonic()}

    def at_rest() -> bool:
        p = np.asarray(client_camera(dash).position).copy()
        if not np.allclose(p, last["p"], atol=1e-6):
            last.update(p=p, at=time.monotonic())
        return time.monotonic() - last["at"] >= 1.0

    poll(what, at_rest)
    return last["p"]


def test_the_users_camera_is_kept_across_edits_and_replays(page: Any, dash: Any) -> None:
    path = to_display(dash.runner.snapshot().reference_path)
    poll("the first framing", lambda: framed(dash, path))
    before = camera_at_rest(dash, "the framing to come to rest")
    canvas = page.locator("canvas").first
    box = canvas.bounding_box()
    cx, cy = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
    page.mouse.move(cx, cy)
    page.mouse.down()
    page.mouse.move(cx + 120, cy + 40, steps=8)
    page.mouse.up()
    poll("the page to report the user's orbit",
         lambda: np.linalg.norm(np.asarray(client_camera(dash).position) - before) > 0.5)
    moved = camera_at_rest(dash, "the user's orbit to come to rest")
    assert np.linalg.norm(moved - before) > 0.5  # the orbit stayed
    dash.runner.propose({"mpc.q[0]": 31.0})  # a hot edit
    poll("the edit applied", lambda: dash.runner.snapshot().cfg.mpc.q[0] == 31.0)
    run_id = dash.runner.snapshot().run_id
    dash.runner.reset()  # a reset (like a replay from t = 0) is not a new view either
    poll("the reset", lambda: dash.runner.snapshot().run_id > run_id)
    seq = dash.runner.snapshot().seq
    poll("the render loop to see it", lambda: dash.runner.snapshot().seq > seq + 2)
    holds("the user's camera kept",
          lambda: np.allclose(client_camera(dash).position, moved, atol=1e-6), 1.0)


# --- sliders ---------------------------------------------------------------------------------

DOFS = ("u", "v", "w", "r")
CARD_FIELDS = (
    [("MPC", f"Q {p}", f"mpc.q[{i}]") for i, p in enumerate(("x", "y", "z", "psi"))]
    + [("MPC", f"R {d}", f"mpc.r[{i}]") for i, d in enumerate(DOFS)]
    + [("SMC", f"{name} {d}", f"smc.{field}[{i}]")
       for field, name in (("lam", "Lambda"), ("k", "K"), ("gamma", "Gamma"))
       for i, d in enumerate(DOFS)]
    + [("Limits", f"{p}{d} {end}", f"limits.{p}nu_{end}[{i}]")
       for p in ("", "d") for i, d in enumerate(DOFS) for end in ("min", "max")])
"""(folder, label, path) of every slider the card asks for: weights, SMC gains, velocity and
increment limits."""


def binding(dash: Any, path: str) -> Any:
    """The dashboard's slider binding of ``path``."""
    return next(b for b in dash.panels.bindings if b.paths == (path,) and b.throttled)


def thumb(page: Any, dash: Any, path: str) -> Any:
    return page.locator(f'[id="{binding(dash, path).handle._impl.uuid}"] [role=slider]')


def open_folders(page: Any, *names: str) -> None:
    for name in names:
        page.get_by_text(name, exact=True).first.click()


def export(page: Any, tmp_path: Path, name: str) -> config.RunConfig:
    with page.expect_download() as info:
        page.get_by_role("button", name="Export config", exact=True).click()
    path = tmp_path / name
    info.value.save_as(path)
    return config.loads(path.read_bytes())


def test_every_card_slider_exists_and_moves_its_field(page: Any, dash: Any,
                                                      tmp_path: Path) -> None:
    before = dash.runner.latest_config()
    dash.runner.pause()  # a software-rendered page acts faster without the run drawing
    open_folders(page, "SMC", "Limits")
    for _, label, path in CARD_FIELDS:
        b = binding(dash, path)
        assert b.handle.label in (label, f"{label} (log)")
        key = "ArrowLeft" if b.handle.value >= b.handle.max else "ArrowRight"
        t = thumb(page, dash, path)
        t.focus()
        page.keyboard.press(key)
    poll("every field changed in the running config",
         lambda: all(get_path(dash.runner.latest_config(), p) != get_path(before, p)
                     for _, _, p in CARD_FIELDS))
    exported = export(page, tmp_path, "moved.json")
    for _, label, path in CARD_FIELDS:
        old, new = get_path(before, path), get_path(exported, path)
        assert new != old, label
        # One step of the slider: a small move (a log slider's step is 10**0.01 = 1.023 x).
        assert abs(new - old) <= 0.05 * max(abs(old), 1.0) + 0.11, (label, old, new)


def test_a_drag_is_a_few_proposals_and_the_last_value_is_applied_and_previewed(
        page: Any, dash: Any) -> None:
    path = "mpc.r[0]"
    b = binding(dash, path)
    received: list[tuple[float, float]] = []  # (server's clock, value) of each page value
    record = dash.panels._record
    dash.panels._record = lambda bb, client, value: (  # type: ignore[method-assign]
        received.append((time.monotonic(), value))
        if bb is b and client is not None else None,
        record(bb, client, value))
    box = thumb(page, dash, path).bounding_box()
    track = page.locator(f'[id="{b.handle._impl.uuid}"]').bounding_box()
    y = box["y"] + box["height"] / 2
    x0, x1 = track["x"] + 0.2 * track["width"], track["x"] + 0.8 * track["width"]
    proposals0 = dash.panels.proposals
    page.mouse.move(box["x"] + box["width"] / 2, y)
    page.mouse.down()
    page.mouse.move(x0, y, steps=10)
    page.mouse.move(x1, y, steps=60)
    page.mouse.up()
    poll("the drag's values to arrive", lambda: len(received) >= 10)
    # The drag is over when the page's thumb, the server's slider and the last value the page
    # sent agree.
    final = poll("the slider's last value",
                 lambda: (v := b.handle.value) == received[-1][1]
                 and float(thumb(page, dash, path).get_attribute("aria-valuenow")) == v
                 and (v,))[0]
    value = b.from_position(final)
    poll("the last value running", lambda: dash.runner.latest_config().mpc.r[0] == value)
    proposals = dash.panels.proposals - proposals0
    span = received[-1][0] - received[0][0]
    # The first value at once, then at most one per throttle period while values came, then
    # the last: bounded by how long the page kept sending (a slow page sends for longer, which
    # widens the bound but never breaks it). That the values between are dropped, not queued,
    # is test_sliders' test on a controlled clock.
    assert 1 <= proposals <= 2 + math.ceil(span / dash.panels.throttle_s), (
        proposals, span, len(received))
    poll("the preview of the last value",
         lambda: (p := dash.tune.preview.latest()) is not None and p.cfg.mpc.r[0] == value
         and not dash.tune.preview.pending)


def test_an_imported_value_beyond_the_sliders_survives(page: Any, dash: Any,
                                                       tmp_path: Path) -> None:
    cfg = load_preset("spiral", PRESETS)
    r_lo, r_hi = binding(dash, "mpc.r[0]").handle.min, binding(dash, "mpc.r[0]").handle.max
    big_r = float(f"{10 ** (r_hi + 1):.6g}")  # a decade beyond the slider's end
    u_max = float(binding(dash, "limits.nu_max[0]").handle.max) + 1.5
    data = json.loads(config.dumps(cfg))
    data["mpc"]["r"][0] = big_r
    data["limits"]["nu_max"][0] = u_max
    choose_file(page, "Import config", {"name": "wide.json", "mimeType": "application/json",
                                        "buffer": json.dumps(data).encode()})
    poll("the imported config running",
         lambda: (c := dash.runner.latest_config()).mpc.r[0] == big_r
         and c.limits.nu_max[0] == u_max)
    r, u = binding(dash, "mpc.r[0]"), binding(dash, "limits.nu_max[0]")
    poll("the sliders widened to show the values",
         lambda: r.handle.max >= math.log10(big_r) - 1e-9 and u.handle.max >= u_max
         and abs(r.handle.value - math.log10(big_r)) < 1e-9 and u.handle.value == u_max)
    assert r.handle.min == r_lo
    # Another slider moved: the imported values are kept (nothing clips them).
    t = thumb(page, dash, "mpc.q[0]")
    t.focus()
    page.keyboard.press("ArrowRight")
    poll("the other edit", lambda: dash.runner.latest_config().mpc.q[0] != cfg.mpc.q[0])
    exported = export(page, tmp_path, "kept.json")
    assert exported.mpc.r[0] == big_r and exported.limits.nu_max[0] == u_max
