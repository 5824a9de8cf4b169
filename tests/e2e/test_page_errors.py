"""No JavaScript error in the dashboard's pages: at load, and over a whole session.

Every browser test fails on a page error (tests/e2e/conftest.py); the tests here make sure
there is something to fail on: that the watch catches an error thrown while a page loads, that
the plots' first draws at load raise none (they did, on every load, before the draw guard of
``uuv_dash.dashboard.plotly_page``: docs/reliability.md, F17), and that a session touching
every folder, every preset, a tuning job and a second page logs none either.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest
import viser
from pagewatch import CHROMIUM, PageErrors
from support import PATIENCE, extra, poll
from test_browser import LOAD_MS, PRESETS, choose, open_page, start_dashboard
from test_tuning import fill_number, open_folder, plotly_plot

from uuv_dash.presets import load_preset, preset_names

extra("playwright.sync_api")
pytestmark = [
    pytest.mark.e2e,
    pytest.mark.xdist_group("browser"),
    pytest.mark.skipif(not CHROMIUM.exists(), reason=f"no Chromium at {CHROMIUM}"),
]

DRAWN_JS = """([lo, hi, charts]) => {
  const plots = [...document.querySelectorAll('.js-plotly-plot')];
  const uplots = Object.values((window.__viserTestpoints || {}).uplots || {});
  return plots.length >= lo && plots.length <= hi
      && plots.every(gd => gd.isConnected && gd._fullLayout
                           && gd._fullData && gd._fullData.length > 0)
      && uplots.filter(({chart}) => chart.root.isConnected).length >= charts;
}"""
"""Every plot of the page drawn where it stays: as many plotly divs as the server made for the
mounted part of the page (between ``lo`` and ``hi``), each with plotly's drawn state (a div
purged or cut short has none), and the live uPlot charts in the page."""
STATUS_TAB, LIVE_TAB = "Status and preview", "Live plots"


@pytest.fixture
def dash() -> Iterator[Any]:
    # The paper's 30 s spiral: what the tuning job's trials simulate in full.
    d = start_dashboard(load_preset("spiral", PRESETS))
    yield d
    d.stop()


def plot_count(dash: Any, status_tab: bool) -> tuple[int, int]:
    """(fewest, most) plotly plots the page holds: the Pareto front (left panel) and the
    plotly live plots, if the dashboard draws them with plotly; with the right panel's status
    tab in front, the constraint activity too. A tab is mounted when it is first brought to
    the front and may stay mounted behind the other, so with the live tab in front the
    activity plot may be there or not; wherever it is, it must have drawn."""
    always = len(dash.plots) + (dash.tune.pareto_plot is not None)
    activity = int(dash.tune.activity_plot is not None)
    return (always + activity, always + activity) if status_tab else (always,
                                                                      always + activity)


def wait_drawn(page: Any, dash: Any, status_tab: bool = False) -> None:
    charts = 0 if status_tab or dash.charts is None else len(dash.charts.charts)
    page.wait_for_function(DRAWN_JS, arg=[*plot_count(dash, status_tab), charts],
                           timeout=LOAD_MS)


def through_the_tabs(page: Any, dash: Any) -> None:
    """The right panel's status tab to the front (mounting its plot) and back (unmounting it),
    each time until every plot there has drawn."""
    page.get_by_role("tab", name=STATUS_TAB).click()
    wait_drawn(page, dash, status_tab=True)
    page.get_by_role("tab", name=LIVE_TAB).click()
    wait_drawn(page, dash)


def folders(dash: Any) -> list[tuple[str, list[str]]]:
    """Every folder of the dashboard's GUI, in creation order: its label and the labels of the
    folders it sits in, outermost first (an ``exact values`` folder sits in its slider's)."""
    handles = dash.server.gui._container_handle_from_uuid
    out = []
    for h in handles.values():
        if not (isinstance(h, viser.GuiFolderHandle) and h.label):
            continue
        outer: list[str] = []
        parent = handles.get(h._impl.parent_container_id)
        while isinstance(parent, viser.GuiFolderHandle):
            outer.insert(0, parent.label)
            parent = handles.get(parent._impl.parent_container_id)
        out.append((h.label, outer))
    return out


FOLDER_OPEN_JS = """(label) => {
  // A folder is its label's Paper followed by a Collapse holding its contents; a closed
  // Collapse is hidden (display: none once its transition has ended).
  const el = [...document.querySelectorAll('div')].find(d => d.firstChild
      && d.firstChild.nodeType === 3 && d.firstChild.textContent === label
      && d.nextElementSibling);
  if (!el) return null;
  const body = el.nextElementSibling;
  return getComputedStyle(body).display !== 'none' && body.getBoundingClientRect().height > 0;
}"""


def toggle_folder(page: Any, label: str, to_open: bool) -> None:
    state = page.evaluate(FOLDER_OPEN_JS, label)
    assert state is not None, f"no folder {label!r} in the page"
    if state != to_open:
        open_folder(page, label)
    page.wait_for_function(f"(l) => ({FOLDER_OPEN_JS})(l) === {str(to_open).lower()}",
                           arg=label)


def test_the_watch_catches_an_error_thrown_while_the_page_loads(
        contexts: Any, dash: Any, page_errors: PageErrors) -> None:
    context = contexts()
    # Thrown during the page's load, before any test code could attach a listener to it.
    context.add_init_script("""
      window.addEventListener('DOMContentLoaded', () => {
        console.error('injected console error');
        setTimeout(() => { throw new Error('injected fault at load'); }, 0);
        Promise.reject(new Error('injected rejection'));
      });""")
    pg = context.new_page()
    pg.goto(f"http://127.0.0.1:{dash.port}", timeout=LOAD_MS)
    poll("the three injected errors", lambda: (page_errors.flush(), len(page_errors.errors))[1]
         >= 3)
    seen = "\n".join(page_errors.errors)
    assert "injected fault at load" in seen and "injected rejection" in seen
    assert "console.error" in seen and "injected console error" in seen
    with pytest.raises(AssertionError, match="3 JavaScript error"):
        page_errors.check()
    page_errors.clear()  # caused on purpose: the test itself passes


PURGE_DURING_DRAW_JS = """() => {
  // What viser's dock does to a plot at load: draw, detach and purge within one task.
  const gd = document.createElement('div');
  document.body.appendChild(gd);
  window.__probe = gd;
  Plotly.newPlot(gd, [{y: [1, 3, 2]}], {title: {text: 'probe'}, yaxis: {automargin: true}});
  gd.remove();
  Plotly.purge(gd);
  return gd._fullLayout !== undefined;  // the purge waits for the pending draw
}"""


def test_a_plot_purged_while_its_first_draw_is_pending_raises_nothing(
        contexts: Any, dash: Any, page_errors: PageErrors) -> None:
    page = open_page(contexts, dash)
    page.wait_for_function("() => window.Plotly && window.Plotly.__uuvDrawGuard",
                           timeout=LOAD_MS)
    assert page.evaluate(PURGE_DURING_DRAW_JS) is True
    # ...and purges once the draw is done: plotly's state leaves the div.
    page.wait_for_function("() => window.__probe._fullLayout === undefined && !window.__probe.data")
    page_errors.check("the purged probe plot")


def test_three_page_loads_draw_every_plot_without_a_page_error(
        contexts: Any, dash: Any, page_errors: PageErrors) -> None:
    page = open_page(contexts, dash)
    for load in range(3):
        if load:
            page.reload(timeout=LOAD_MS)  # while the simulation runs
        wait_drawn(page, dash)
        through_the_tabs(page, dash)
        assert dash.runner.snapshot().playing
        page_errors.check(f"page load {load + 1}")


def test_a_session_of_every_folder_preset_tuning_job_and_a_second_page_has_no_page_error(
        contexts: Any, dash: Any, page_errors: PageErrors) -> None:
    page = open_page(contexts, dash)
    for load in range(3):
        if load:
            page.reload(timeout=LOAD_MS)
            page.get_by_text("Np", exact=True).first.wait_for(timeout=LOAD_MS)
        wait_drawn(page, dash)
        through_the_tabs(page, dash)
    poll("the browser to register", lambda: len(dash.server.get_clients()) == 1)

    found = folders(dash)
    assert {"MPC", "Limits", "Tune", "Baseline", "SMC exact values"} <= {f for f, _ in found}
    for label, outer in found:  # open and close, leaving each (and those around it) as it was
        were_open = [page.evaluate(FOLDER_OPEN_JS, o) for o in outer]
        for o in outer:
            toggle_folder(page, o, True)
        was_open = page.evaluate(FOLDER_OPEN_JS, label)
        toggle_folder(page, label, not was_open)
        toggle_folder(page, label, was_open)
        for o, state in reversed(list(zip(outer, were_open, strict=True))):
            toggle_folder(page, o, state)
    page_errors.check("the folder toggles")

    others = [n for n in preset_names(PRESETS) if n != "spiral"]
    assert others
    for name in [*others, "spiral"]:
        run_id = dash.runner.snapshot().run_id
        choose(page, "Preset", name)
        poll(f"the {name} preset running", lambda name=name, run_id=run_id:
             (s := dash.runner.snapshot()).preset == name and s.run_id > run_id)
    wait_drawn(page, dash)
    through_the_tabs(page, dash)
    page_errors.check("the preset switches")

    dash.runner.pause()  # the page acts faster without a playing scene to render
    toggle_folder(page, "Tune", True)
    fill_number(page, "Trials", 6)
    fill_number(page, "Workers", 1)
    poll("6 trials, 1 worker", lambda: dash.tune.trials.value == 6
         and dash.tune.workers.value == 1)
    page.get_by_role("button", name="Start tuning", exact=True).click()
    poll("the job to start", lambda: dash.tune.job.state().job == 1)
    dash.runner.play()  # the simulation keeps running beside the tuner
    poll("6 finished trials", lambda: (s := dash.tune.job.state()).state == "finished"
         and len(s.trials) == 6, timeout=10 * PATIENCE)
    poll("the Pareto front's 6 points in the page",
         lambda: (p := plotly_plot(page, "Pareto front", dash.tune.pareto_plot))
         and p["feasible"]["n"] + p["infeasible"]["n"] == 6)
    page_errors.check("the tuning job")

    second = open_page(contexts, dash)
    wait_drawn(second, dash)
    poll("two browsers", lambda: len(dash.server.get_clients()) == 2)
    second.context.close()
    poll("one browser left", lambda: len(dash.server.get_clients()) == 1)
    wait_drawn(page, dash)
    # (every error of either page, to the end, is checked once more after the test body)
