"""Live plots in real Chromium: how often each plot redraws, and what it costs the server.

For each plot path (``figure``: a refilled ``go.Figure`` that viser validates and serialises,
the old way; ``stream``: :mod:`uuv_dash.dashboard.stream`) and 1 or 2 headless Chromium pages,
the dashboard runs the spiral at x1 in a child process (``python -m benchmarks.plot_stream
--child PATH``) with its default rates (scene 30 Hz, plots 5 Hz). After a warm-up the parent
counts, over a window:

- each plot's ``plotly_afterplot`` events on each page (listeners installed in the page): its
  redraws per second, as the redraws after its last one before the window over the time from
  that one to its last one in the window (a plain count over the window, off by up to one
  redraw at each edge, is reported beside it);
- the page's animation frames per second (``requestAnimationFrame``): is the page saturated?
  and the synchronous time of each ``Plotly.react`` call (viser's client redraws a plot with
  it), per call and as a share of the page's time;
- the server process's CPU time (user + system, all threads; psutil) and that of the browser's
  processes, as fractions of one core;
- from the child: the render loop's time per plot refresh (frame, serialise, queue; the
  dashboard's own ``plot_ms``), plot refreshes and 3D scene updates per second.

A third kind of row, ``no redraw``, runs the stream path with ``Plotly.react`` made a no-op in
the pages once every plot has drawn: its frame rate is the most often any plot could redraw on
this machine, since viser's client applies a batch of messages that touches the 3D scene (and
whatever is queued behind one) in its next rendered 3D frame, and the dashboard's plot updates
travel with its 30 Hz scene updates.

Only the live plots (the five refreshed at ``plot_hz``, found by title) are counted; the Pareto
front and the constraint activity redraw when they change.

The measurements alternate between the row kinds (figure, stream, stream, figure, ...), so
both see the same machine; every number is from one run.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from collections import deque
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.common import ROOT, from_tests, preset, timed
from benchmarks.runner_cpu import _Child

PATHS = ("figure", "stream")
CEILING = "no redraw"
"""A third row kind: the stream path with the page's ``Plotly.react`` made a no-op once every
plot has drawn. viser's client drains its message queue in the three.js frame loop (only a
batch of GUI messages alone on an empty queue is applied at once), and with the scene updated at
30 Hz the queue is rarely empty, so in practice no plot can redraw more often than the
page renders frames; this row's frame rate is that ceiling on this machine, plots costing
nothing."""
ROWS = (*PATHS, CEILING)
CHROMIUM = Path("/usr/bin/chromium")
# As tests/e2e/test_browser.py: software rendering, nothing in the background.
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu",
                 "--disable-background-networking", "--disable-component-update",
                 "--disable-sync", "--no-first-run"]
VIEWPORT = {"width": 1280, "height": 800}

# Counts each plot's redraws and the page's animation frames; re-attaches to plot divs that
# appear later (viser mounts them when the figure arrives).
COUNTER_JS = """() => {
  if (window.__redraws) return;
  window.__redraws = {};  // plot title -> plotly_afterplot events
  window.__last = {};  // plot title -> performance.now() of its latest plotly_afterplot
  window.__frames = 0;
  window.__react = [0, 0];  // Plotly.react calls, their synchronous time (ms)
  const wrap = () => {
    if (!window.Plotly || window.Plotly.__timed) return;
    const react = window.Plotly.react;
    window.Plotly.react = function (...args) {
      const t0 = performance.now();
      const out = react.apply(this, args);
      window.__react[0]++;
      window.__react[1] += performance.now() - t0;
      return out;
    };
    window.Plotly.__timed = true;
  };
  const frame = () => { window.__frames++; requestAnimationFrame(frame); };
  requestAnimationFrame(frame);
  const attach = () => document.querySelectorAll('.js-plotly-plot').forEach((gd) => {
    const title = gd.layout && gd.layout.title && gd.layout.title.text;
    if (gd.__counted || typeof gd.on !== 'function' || !title) return;
    gd.__counted = true;
    window.__redraws[title] = window.__redraws[title] || 0;
    gd.on('plotly_afterplot', () => {
      window.__redraws[title]++;
      window.__last[title] = performance.now();
    });
  });
  wrap();
  attach();
  setInterval(() => { wrap(); attach(); }, 250);
}"""
READ_JS = ("() => [Object.assign({}, window.__redraws), window.__frames, "
           "window.__react.slice(), performance.now(), Object.assign({}, window.__last)]")
STUB_JS = "() => { window.Plotly.react = () => Promise.resolve(); }"


def live_titles() -> tuple[str, ...]:
    """The titles of the live plots (the ones refreshed at ``plot_hz``), as their builders set
    them; the Pareto front and the constraint activity redraw only when they change."""
    from uuv_dash.dashboard.plots import PLOTS

    return tuple(new().layout.title.text for new, _ in PLOTS.values())


def _wait(what: str, pred: Callable[[], Any], timeout: float = 90.0) -> Any:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        value = pred()
        if value:
            return value
        time.sleep(0.1)
    raise TimeoutError(f"timed out waiting for {what}")


def _cpu_s(procs: Sequence[Any]) -> dict[int, float]:
    """pid -> CPU time (user + system) of the processes still alive."""
    out = {}
    for proc in procs:
        try:
            t = proc.cpu_times()
            out[proc.pid] = t.user + t.system
        except Exception:  # exited meanwhile: its share is not counted
            continue
    return out


def measure(path: str, pages: int, browser: Any, window_s: float, warmup_s: float,
            rep: int = 0) -> dict[str, Any]:
    """One row: ``pages`` Chromium pages on a dashboard whose plots take ``path`` (or the
    stream path with the redraws stubbed out in the pages: :data:`CEILING`)."""
    import psutil

    row: dict[str, Any] = {"path": path, "pages": pages, "rep": rep, "window_s": window_s}
    titles = live_titles()
    child_path = "stream" if path == CEILING else path
    cmd = [sys.executable, "-m", "benchmarks.plot_stream", "--child", child_path]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    contexts: list[Any] = []
    page_errors = from_tests("pagewatch").PageErrors()
    with tempfile.TemporaryFile("w+") as err:
        child = _Child(cmd, err, env)
        try:
            port = json.loads(child.ask("stats"))["port"]
            tabs = []
            for _ in range(pages):
                ctx = page_errors.watch(browser.new_context(viewport=VIEWPORT))
                contexts.append(ctx)
                tab = ctx.new_page()
                tab.goto(f"http://127.0.0.1:{port}")
                tab.evaluate(COUNTER_JS)
                tabs.append(tab)
            for tab in tabs:
                _wait("every live plot drawing", lambda tab=tab: all(
                    tab.evaluate(READ_JS)[0].get(t) for t in titles))
                if path == CEILING:
                    tab.evaluate(STUB_JS)
            time.sleep(warmup_s)
            server = psutil.Process(child.proc.pid)
            chrome = [p for p in psutil.Process().children(recursive=True)
                      if "chrom" in p.name().lower()]
            # Each source is read on its own clock (a page answers late when it is busy): the
            # pages' counts over their performance.now(), the child's over its monotonic
            # clock, the CPU times over the parent's.
            w0, c0, b0 = time.perf_counter(), _cpu_s([server]), _cpu_s(chrome)
            s0 = json.loads(child.ask("stats"))
            r0 = [tab.evaluate(READ_JS) for tab in tabs]
            time.sleep(window_s)
            r1 = [tab.evaluate(READ_JS) for tab in tabs]
            s1 = json.loads(child.ask("stats"))
            w1, c1, b1 = time.perf_counter(), _cpu_s([server]), _cpu_s(chrome)
            wall = w1 - w0
            page_errors.flush()
        except Exception as err_:  # reported in the table; the other rows still run
            child.kill()
            return {**row, "status": "skipped", "reason": f"{type(err_).__name__}: {err_}"}
        finally:
            for ctx in contexts:
                ctx.close()
        child.stop()
    page_errors.check(f"the pages of the {path} row")  # a page error fails the benchmark
    spans = [(b[3] - a[3]) / 1e3 for a, b in zip(r0, r1, strict=True)]  # s, per page
    # A count over a fixed window is off by up to one redraw at each edge (+-0.07/s over 15 s,
    # whatever the page does); the redraws after the last one before the window, over the time
    # from it to the last one in the window, are not.
    counted = [(b[0][t] - a[0][t]) / span for a, b, span in zip(r0, r1, spans, strict=True)
               for t in titles]
    rates = [(b[0][t] - a[0][t]) / ((b[4][t] - a[4][t]) / 1e3) if b[0][t] > a[0][t] else 0.0
             for a, b in zip(r0, r1, strict=True) for t in titles]
    frames = [(b[1] - a[1]) / span for a, b, span in zip(r0, r1, spans, strict=True)]
    calls = sum(b[2][0] - a[2][0] for a, b in zip(r0, r1, strict=True))
    react_ms = sum(b[2][1] - a[2][1] for a, b in zip(r0, r1, strict=True))
    child_s = s1["clock"] - s0["clock"]
    plot_ms = s1["plot_ms"][s0["refreshes"]:]
    browsers = sum(b1[pid] - b0[pid] for pid in b1 if pid in b0)
    stubbed = path == CEILING  # no redraws by construction: only the frame rate counts
    return {**row, "status": "measured",
            "redraws_min": None if stubbed else min(rates),
            "redraws_mean": None if stubbed else float(np.mean(rates)),
            "counted_min": None if stubbed else min(counted),
            "page_fps": float(np.mean(frames)),
            "react_ms": react_ms / calls if calls else None,
            "react_share": react_ms / 1e3 / sum(spans),
            "server_cpu": (c1[server.pid] - c0[server.pid]) / wall,
            "browsers_cpu": browsers / wall,
            "refresh_median_ms": float(np.median(plot_ms)) if plot_ms else None,
            "refresh_p95_ms": float(np.percentile(plot_ms, 95)) if plot_ms else None,
            "refreshes_per_s": (s1["refreshes"] - s0["refreshes"]) / child_s / len(titles),
            "scene_per_s": (s1["scene"] - s0["scene"]) / child_s,
            "achieved_speed": (s1["t"] - s0["t"]) / child_s}


def run(window_s: float, warmup_s: float, pages: Sequence[int] = (1, 2), reps: int = 1,
        log: Callable[[str], None] = print) -> list[dict[str, Any]]:
    """The ``plot_stream`` table: both paths, alternating, for each page count."""
    base = {"window_s": window_s}
    try:
        import psutil  # noqa: F401
        from playwright.sync_api import sync_playwright
    except ImportError as err:
        return [{**base, "path": p, "pages": n, "status": "skipped",
                 "reason": f"not installed: {err.name}"} for n in pages for p in ROWS]
    if not CHROMIUM.exists():
        return [{**base, "path": p, "pages": n, "status": "skipped",
                 "reason": f"no Chromium at {CHROMIUM}"} for n in pages for p in ROWS]
    rows = []
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=str(CHROMIUM), headless=True,
                                     args=CHROMIUM_ARGS)
        try:
            for rep in range(reps):
                for i, n in enumerate(pages):
                    # Which path goes first alternates, per page count and across page counts.
                    order = ROWS if (rep + i) % 2 == 0 else ROWS[::-1]
                    for path in order:
                        log(f"plot_stream: {path}, {n} page(s), rep {rep + 1}/{reps}")
                        rows.append(measure(path, n, browser, window_s, warmup_s, rep))
        finally:
            browser.close()
    return sorted(rows, key=lambda r: (r["pages"], ROWS.index(r["path"]), r.get("rep", 0)))


def ratios(rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per page count: stream / figure medians over the repetitions (same run)."""
    out = []
    for n in sorted({r["pages"] for r in rows}):
        got = {p: [r for r in rows if r["pages"] == n and r["path"] == p
                   and r["status"] == "measured"] for p in PATHS}
        if not all(got.values()):
            continue

        def med(p: str, key: str, got: dict = got) -> float:
            return float(np.median([r[key] for r in got[p]]))

        def ratio(key: str) -> float:
            # A path whose slowest plot never redrew in the window has no ratio (nan).
            base = med("figure", key)
            return med("stream", key) / base if base > 0 else None

        out.append({"pages": n, "redraws_ratio": ratio("redraws_min"),
                    "server_cpu_ratio": ratio("server_cpu"),
                    "refresh_ms_ratio": ratio("refresh_median_ms")})
    return out


COLUMNS = [("path", "plot path"), ("pages", "pages"), ("rep", "rep"),
           ("redraws_min", "redraws/s, slowest plot"), ("redraws_mean", "redraws/s, mean"),
           ("counted_min", "redraws in the window / s, slowest plot"),
           ("page_fps", "page frames/s"), ("react_ms", "Plotly.react ms"),
           ("react_share", "page time in Plotly.react"), ("server_cpu", "server CPU (of one core)"),
           ("browsers_cpu", "browsers CPU (cores)"), ("refresh_median_ms", "refresh median ms"),
           ("refresh_p95_ms", "refresh p95 ms"), ("refreshes_per_s", "refreshes/s/plot"),
           ("scene_per_s", "scene updates/s"), ("achieved_speed", "speed"), ("status", "status")]
RATIO_COLUMNS = [("pages", "pages"), ("redraws_ratio", "redraws/s (slowest plot), stream/figure"),
                 ("server_cpu_ratio", "server CPU, stream/figure"),
                 ("refresh_ms_ratio", "refresh median ms, stream/figure")]


# --- the child --------------------------------------------------------------------------------


def simulated(snap: Any, duration: float) -> float:
    """Simulated seconds since the dashboard started: replays (Loop) count whole runs. Run ids
    start at 1 and grow by one per replay (nothing else restarts the run here)."""
    return (snap.run_id - 1) * duration + snap.t


def _child(path: str) -> int:
    """The dashboard on the spiral at x1; answers each "stats" line with a JSON line."""
    answers = os.fdopen(os.dup(1), "w", buffering=1)
    os.dup2(2, 1)  # whatever a library prints goes to stderr, not into the answers
    sys.stdout = sys.stderr
    from uuv_dash.dashboard.server import Dashboard

    # The paper's 30 s spiral as a user gets it, replayed from t = 0 at its end (Loop), so a
    # measurement never sees a paused run. (An hour-long run, used before, also made the
    # whole-run preview an hour of samples and the server simulate it beside the measurement.)
    cfg = preset("spiral")
    dash = Dashboard(cfg, preset="spiral", host="127.0.0.1", port=0, speed=1.0, playing=True,
                     plot_path=path, loop=True)
    dash.plot_ms = deque(maxlen=1_000_000)  # every refresh of the run, not just the recent
    scene: list[float] = []
    dash.scene.update = timed(dash.scene.update, scene)  # type: ignore[method-assign]
    dash.start()
    try:
        for line in sys.stdin:
            if line.strip() == "stop":
                break
            print(json.dumps({"port": dash.port, "clock": time.monotonic(),
                              "t": simulated(dash.runner.snapshot(), cfg.sim.duration),
                              "refreshes": len(dash.plot_ms), "plot_ms": list(dash.plot_ms),
                              "scene": len(scene)}), file=answers, flush=True)
    finally:
        dash.stop()
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--child", choices=PATHS, required=True)
    args = parser.parse_args(argv)
    return _child(args.child)


if __name__ == "__main__":
    sys.exit(main())
