"""The dashboard in real headless Chromium (Debian's /usr/bin/chromium, Playwright's sync API).

Each test gets a fresh in-process dashboard on 127.0.0.1 (any free port) and a new browser
context; the browser itself is shared by the module. Assertions poll the server's state or use
Playwright's ``expect`` rather than sleeping, with generous timeouts (software WebGL on a shared
2-core machine can make a page answer many times slower than on a quiet day). A screenshot of
the page lands in tests/e2e/artifacts/.
"""

from __future__ import annotations

import csv
import io
import os
import re
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from pagewatch import CHROMIUM
from support import PATIENCE, extra, holds, poll, type_into

from uuv_dash import config
from uuv_dash.presets import load_preset

ROOT = Path(__file__).resolve().parents[2]
PRESETS = ROOT / "presets"
ARTIFACTS = Path(__file__).resolve().parent / "artifacts"
VIEWPORT = {"width": 1280, "height": 800}

if os.environ.get("CI") and not CHROMIUM.exists():
    # CI installs Chromium (.ci/run): a missing browser there is a broken setup, not a skip.
    raise RuntimeError(f"CI is set but there is no Chromium at {CHROMIUM}")
sync_api = extra("playwright.sync_api")
expect = sync_api.expect
PlaywrightTimeout = sync_api.TimeoutError
expect.set_options(timeout=PATIENCE * 1000)
LOAD_MS = 3 * PATIENCE * 1000
"""The first load of a page (plotly, the scene and every widget in software WebGL)."""
pytestmark = [
    pytest.mark.e2e,
    # One worker runs every browser test and the soak, one after the other: two Chromiums
    # rendering WebGL in software at once would starve each other on a 2-core machine.
    pytest.mark.xdist_group("browser"),
    pytest.mark.skipif(not CHROMIUM.exists(), reason=f"no Chromium at {CHROMIUM}"),
]


def start_dashboard(cfg: config.RunConfig | None = None, **options: Any) -> Any:
    """A started dashboard on ``cfg`` (default: the spiral preset run for 600 s, long enough
    not to reach the end and pause while a slow software-rendered page works), on the shipped
    presets and a free local port. Its scene at 10 Hz: headless Chromium renders WebGL in
    software, and 30 frames/s of it starve the page (every Playwright action then waits);
    what the tests check does not depend on it."""
    from uuv_dash.dashboard.server import Dashboard

    if cfg is None:
        cfg = config.with_values(load_preset("spiral", PRESETS), {"sim.duration": 600.0})
    d = Dashboard(cfg, preset="spiral", presets_dir=PRESETS, host="127.0.0.1", port=0,
                  scene_hz=10.0, **options)
    d.start()
    return d


def open_page(contexts: Any, dash: Any, **options: Any) -> Any:
    """A new page (in a new watched context) on ``dash``, once its controls are there."""
    context = contexts(**{"viewport": VIEWPORT, **options})
    context.set_default_timeout(PATIENCE * 1000)
    pg = context.new_page()
    pg.goto(f"http://127.0.0.1:{dash.port}", timeout=LOAD_MS)
    pg.get_by_text("Np", exact=True).first.wait_for(timeout=LOAD_MS)
    return pg


def registered_page(contexts: Any, dash: Any, **options: Any) -> Any:
    """:func:`open_page`, returned once ``dash`` holds it as its one client."""
    pg = open_page(contexts, dash, **options)
    poll("the browser to register", lambda: len(dash.server.get_clients()) == 1)
    return pg


@pytest.fixture
def page(contexts: Any, dash: Any) -> Any:
    return registered_page(contexts, dash, accept_downloads=True)


def control_id(page: Any, label: str) -> str:
    """The element id that the GUI label ``label`` names."""
    return page.locator("label").filter(has_text=re.compile(f"^{re.escape(label)}$")) \
        .first.get_attribute("for")


def choose(page: Any, label: str, option: str) -> None:
    """Pick ``option`` in the dropdown labelled ``label``."""
    page.locator(f'[id="{control_id(page, label)}"]').click()
    page.get_by_role("option", name=option, exact=True).click()


def test_page_shows_scene_plots_and_status(page: Any, dash: Any) -> None:
    poll("a 3D canvas", lambda: page.locator("canvas").count() >= 1)
    poll("the live charts", lambda: page.locator(".uplot").count() >= len(dash.charts.handles))
    for title in ("Normalised thrust", "Velocity: command vs actual", "Speed jump",
                  "Tracking error", "Force: demanded"):
        expect(page.get_by_text(title).first).to_be_attached()
    t0 = dash.runner.snapshot().t
    poll("sim time to advance", lambda: dash.runner.snapshot().t > t0 + 0.5)
    ARTIFACTS.mkdir(exist_ok=True)
    page.screenshot(path=str(ARTIFACTS / "dashboard.png"))
    # The status is in the right panel's second tab (only the front tab is in the page).
    page.get_by_role("tab", name="Status and preview").click()
    poll("the status panel", lambda: page.get_by_text(re.compile(r"t = \d+\.\d / 600 s")).count())


def test_np_slider_changes_the_running_controller(page: Any, dash: Any) -> None:
    thumb = page.locator(f'[id="{control_id(page, "Np")}"] [role=slider]')
    thumb.focus()
    for _ in range(5):
        page.keyboard.press("ArrowRight")  # a drag's worth of values: committed as one change
    snap = poll("Np = 15 in the running controller",
                lambda: (s := dash.runner.snapshot()).cfg.mpc.np == 15
                and s.main.predicted is not None and len(s.main.predicted) == 16 and s)
    assert snap.cfg.mpc.nc == 5


def test_nc_above_np_is_rejected_and_reverted(page: Any, dash: Any) -> None:
    box = page.locator(f'[id="{control_id(page, "Nc")}"]').locator("xpath=..") \
        .locator("input").last
    proposals = dash.panels.proposals
    type_into(box, "40", paste=True)
    box.press("Enter")
    # Two steps, so that a failure says which one did not happen: the edit reaching the
    # server, or its refusal reaching the page.
    poll("the server to receive the typed Nc", lambda: dash.panels.proposals > proposals)
    expect(page.get_by_text("Change rejected").first).to_be_visible()
    expect(page.get_by_text(re.compile(r"mpc\.nc: must be <= np")).first).to_be_visible()
    poll("the Nc box to show the running value", lambda: box.input_value() == "5")
    assert dash.runner.snapshot().cfg.mpc.nc == 5


def test_switching_preset_resets_to_it(page: Any, dash: Any) -> None:
    poll("some progress", lambda: dash.runner.snapshot().t > 0.5)
    run_id = dash.runner.snapshot().run_id
    choose(page, "Preset", "polyline")
    expected = load_preset("polyline", PRESETS)
    snap = poll("the polyline preset", lambda: (s := dash.runner.snapshot()).preset == "polyline"
                and s.run_id > run_id and s)
    # Restarted from the preset's initial state (the trail holds the whole run so far; how far
    # the new run has got by now depends on the machine, so t is not bounded).
    assert snap.cfg == expected
    np.testing.assert_allclose(snap.main.trail[0], expected.initial_state.eta[:3])


def test_export_downloads_a_config_the_cli_reruns(page: Any, dash: Any, tmp_path: Path) -> None:
    dash.runner.propose({"mpc.q[0]": 25.0})  # an edit the export must carry
    poll("the edit to apply", lambda: dash.runner.snapshot().cfg.mpc.q[0] == 25.0)
    with page.expect_download() as info:
        page.get_by_role("button", name="Export config", exact=True).click()
    path = tmp_path / "exported.json"
    info.value.save_as(path)
    cfg = config.loads(path.read_bytes())
    assert cfg.mpc.q[0] == 25.0 and cfg.meta.preset == "spiral" and cfg.meta.exported_at
    assert {"numpy", "piqp", "plotly", "scipy", "uuv_dash", "viser"} <= set(dict(cfg.meta.versions))
    out = tmp_path / "run.csv"
    done = subprocess.run([sys.executable, "-m", "uuv_dash", "run", str(path), "--set",
                           "sim.duration=1", "--csv", str(out)], cwd=ROOT, capture_output=True,
                          text=True, timeout=10 * PATIENCE,
                          env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert done.returncode == 0, done.stderr
    last = list(csv.DictReader(io.StringIO(out.read_text())))[-1]
    # The same config re-run in the dashboard from t = 0 reaches the same pose at t = 1 s.
    dash.runner.pause()
    dash.runner.reset()
    dash.runner.step(10)
    snap = poll("10 steps", lambda: (s := dash.runner.snapshot()).main.steps == 10 and s)
    cli_eta = [float(last[f"eta_{n}"]) for n in ("x", "y", "z", "psi")]
    np.testing.assert_allclose(snap.main.eta_now, cli_eta, rtol=0, atol=1e-9)


def choose_file(page: Any, button: str, file: dict[str, Any], attempts: int = 3) -> None:
    """Click the upload button labelled ``button`` (its exact label: the page has more than
    one) and give its file chooser ``file``, checking that the chooser is that button's own
    (viser's button clicks a hidden ``<input type=file id="file_upload_<button id>">``). On a
    starved machine a click has been seen to open no chooser within minutes; each attempt
    waits a third of the patience, and the button is clicked again only when no chooser
    came."""
    target = page.get_by_role("button", name=button, exact=True)
    expect(target).to_have_count(1)
    for attempt in range(attempts):
        try:
            with page.expect_file_chooser(timeout=PATIENCE * 1000 / attempts) as chooser:
                target.click()
        except PlaywrightTimeout:
            if attempt == attempts - 1:
                raise
            continue
        own = f"file_upload_{target.get_attribute('id')}"
        got = chooser.value.element.get_attribute("id")
        assert got == own, f"the chooser of {got}, not of the {button!r} button ({own})"
        chooser.value.set_files(file)
        return


def test_malformed_upload_is_rejected_and_the_sim_keeps_running(page: Any, dash: Any) -> None:
    before = dash.runner.snapshot()
    choose_file(page, "Import config", {"name": "broken.json", "mimeType": "application/json",
                                        "buffer": b'{"mpc": {"np": 12,}'})
    expect(page.get_by_text("Import rejected").first).to_be_visible()
    expect(page.get_by_text(re.compile("malformed JSON")).first).to_be_visible()
    poll("sim time still advancing", lambda: dash.runner.snapshot().t > before.t + 0.5)
    snap = dash.runner.snapshot()
    assert snap.run_id == before.run_id and snap.cfg == before.cfg and snap.playing


def test_two_browsers_share_the_run_and_one_leaving_changes_nothing(
        page: Any, dash: Any, contexts: Any) -> None:
    # Paused while the second page loads: two pages of software WebGL would crawl.
    dash.runner.pause()
    before = poll("a pause", lambda: not (s := dash.runner.snapshot()).playing and s)
    second = open_page(contexts, dash)
    other = second.context
    poll("two browsers", lambda: len(dash.server.get_clients()) == 2)
    second.get_by_role("button", name="Step", exact=True).click()
    stepped = poll("the second browser's step",
                   lambda: (s := dash.runner.snapshot()).main.steps == before.main.steps + 1 and s)
    other.close()
    poll("one browser left", lambda: len(dash.server.get_clients()) == 1)
    # A leaving client gets the chance to (wrongly) change something.
    holds("the paused run unchanged", lambda: not (s := dash.runner.snapshot()).playing
          and s.t == stepped.t and s.cfg == before.cfg, 0.3)
    page.get_by_role("button", name="Play", exact=True).click()  # the first one carries on
    poll("the run to go on", lambda: dash.runner.snapshot().t > stepped.t + 0.3)
