"""The whole-run preview: its latency, and what it costs the simulation thread's pace.

``python -m benchmarks.preview [--window 8] [--samples 20]``, from the repository root.

* **latency**: a config change submitted to the preview worker until its result is published
  (the whole 30 s paper preset simulated headless), while a live simulation runs paced at x1.
* **page**: the same, seen by a user: in headless Chromium, from typing a new value into `R u`
  until the page's preview table shows the new numbers, timed in the page (the 0.3 s edit
  settle, the preview, the render loop's next turn and the websocket included).
* **pace**: a stand-in for the dashboard's simulation thread steps the spiral preset paced at
  x10 (a 10 ms budget per 100 ms control period) and records how late each step ends against
  its due time, with no preview running, with previews back to back in a thread of the same
  process, and with previews back to back in a separate process. The kernels are compiled
  with ``nogil=True``, but PIQP and the Python around the kernels hold the GIL.
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import math
import multiprocessing
import os
import threading
import time
from typing import Any

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np

from benchmarks.common import from_tests, machine_info, preset, table
from uuv_dash import config
from uuv_dash.dashboard.preview import PreviewWorker, whole_run
from uuv_dash.sim import Simulation, compile_kernels

SPEED = 10.0


def _paced_lateness(cfg: config.RunConfig, window_s: float, stop: threading.Event) -> list[float]:
    """Step ``cfg`` paced at x``SPEED`` for ``window_s``; how late (s) each step ended."""
    sim = Simulation(config.with_values(cfg, {"sim.duration": 1e4}))
    late: list[float] = []
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < window_s:
        sim.step()
        due = t0 + sim.t / SPEED
        now = time.perf_counter()
        late.append(max(0.0, now - due))
        if due > now:
            time.sleep(due - now)
    stop.set()
    return late


def _child_preview(text: str) -> float:
    """A preview in a worker process (the config as JSON); returns its RMS error."""
    _, values = whole_run(config.loads(text))
    return float(values["rms_position_error_after_5s_m"] or 0.0)


def _load_thread(cfg: config.RunConfig, stop: threading.Event, nice: int) -> int:
    worker = PreviewWorker(nice=nice)
    n = 0
    try:
        while not stop.is_set():
            gen = worker.submit(config.with_values(cfg, {"mpc.r[0]": 10.0 + n % 20}))
            while not stop.is_set():
                latest = worker.latest()
                if latest is not None and latest.generation == gen:
                    break
                time.sleep(0.001)
            n += 1
    finally:
        worker.stop()
    return n


def _load_process(cfg: config.RunConfig, stop: threading.Event,
                  pool: cf.ProcessPoolExecutor) -> int:
    n = 0
    while not stop.is_set():
        pool.submit(_child_preview, config.dumps(
            config.with_values(cfg, {"mpc.r[0]": 10.0 + n % 20}))).result()
        n += 1
    return n


def pace(cfg: config.RunConfig, window_s: float, rounds: int) -> list[dict[str, object]]:
    """The lateness table; the three conditions take turns ``rounds`` times (the machine's
    load drifts: turns spread it over all three alike)."""
    kinds = ("none", "thread", "thread, nice 10", "process")
    late: dict[str, list[float]] = {k: [] for k in kinds}
    previews = dict.fromkeys(kinds, 0)
    ctx = multiprocessing.get_context("spawn")
    with cf.ProcessPoolExecutor(1, mp_context=ctx) as pool:
        pool.submit(_child_preview, config.dumps(cfg)).result()  # import and load the kernels
        for _ in range(rounds):
            for kind in kinds:
                stop = threading.Event()
                box: list[int] = []
                load = None
                if kind.startswith("thread"):
                    nice = 10 if kind.endswith("10") else 0
                    load = threading.Thread(target=lambda b=box, s=stop, n=nice: b.append(
                        _load_thread(cfg, s, n)))
                elif kind == "process":
                    load = threading.Thread(target=lambda b=box, s=stop: b.append(
                        _load_process(cfg, s, pool)))
                if load is not None:
                    load.start()
                late[kind] += _paced_lateness(cfg, window_s, stop)
                if load is not None:
                    load.join()
                previews[kind] += box[0] if box else 0
    rows = []
    for kind in kinds:
        ms = np.asarray(late[kind]) * 1e3
        rows.append({"preview": kind, "previews": previews[kind], "steps": len(ms),
                     "late p50 (ms)": f"{np.percentile(ms, 50):.2f}",
                     "late p95 (ms)": f"{np.percentile(ms, 95):.2f}",
                     "late p99 (ms)": f"{np.percentile(ms, 99):.1f}",
                     "steps > 10 ms late": f"{(ms > 10.0).mean():.1%}"})
    return rows


def latency(cfg: config.RunConfig, samples: int) -> dict[str, object]:
    stop = threading.Event()
    live = threading.Thread(target=_paced_lateness, args=(cfg, 1e9, stop), daemon=True)
    live.start()
    worker = PreviewWorker()
    out = []
    try:
        for i in range(samples):
            t0 = time.perf_counter()
            gen = worker.submit(config.with_values(cfg, {"mpc.r[0]": 5.0 + i}))
            while (p := worker.latest()) is None or p.generation != gen:
                time.sleep(0.0005)
            out.append(time.perf_counter() - t0)
            time.sleep(0.2)  # the next edit after the user has looked
    finally:
        worker.stop()
        stop.set()
    ms = np.asarray(out) * 1e3
    return {"preset": cfg.name, "duration (s)": cfg.sim.duration, "samples": samples,
            "p50 (ms)": f"{np.percentile(ms, 50):.0f}", "p95 (ms)": f"{np.percentile(ms, 95):.0f}",
            "max (ms)": f"{ms.max():.0f}"}


WATCH_JS = """(id) => {
  window.__rows = () => {
    const t = Array.from(document.querySelectorAll('table'))
      .find(t => t.innerText.includes('peak abs thrust T1'));
    return t ? Array.from(t.querySelectorAll('tbody tr')).map(r => r.innerText).join('|') : '';
  };
  document.getElementById(id).addEventListener('input', () => {
    if (window.__t0 === null) window.__t0 = performance.now();
  }, true);
  new MutationObserver(() => {
    if (window.__t0 !== null && window.__t1 === null && window.__rows() !== window.__before)
      window.__t1 = performance.now();
  }).observe(document.body, {subtree: true, childList: true, characterData: true});
}"""


def page_latency(name: str, samples: int, plot_path: str = "uplot") -> dict[str, object]:
    """An edit of ``R u`` -> the page's preview table changed, ``samples`` times (Chromium),
    with the live plots on ``plot_path`` (``uplot``, or plotly's ``stream``)."""
    import re
    from pathlib import Path

    from playwright.sync_api import sync_playwright

    from uuv_dash.dashboard.server import Dashboard

    # The dashboard's defaults (scene 30 Hz), as a user gets it.
    dash = Dashboard(preset(name), preset=name, presets_dir=Path("presets"), port=0,
                     plot_path=plot_path)
    stamps, wanted = _stamp_stages(dash)
    dash.start()
    out = []
    stages: list[dict[str, float]] = []
    try:
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path="/usr/bin/chromium", headless=True,
                                        args=["--no-sandbox", "--disable-gpu"])
            page_errors = from_tests("pagewatch").PageErrors()
            page = page_errors.watch(browser.new_context(
                viewport={"width": 1500, "height": 950})).new_page()
            page.goto(f"http://127.0.0.1:{dash.port}")
            # The table is in the right panel's second tab (only the front tab is in the page).
            page.get_by_role("tab", name="Status and preview").click(timeout=120_000)
            table = page.locator("table").filter(has_text="peak abs thrust T1").first
            table.wait_for(timeout=120_000)
            page.get_by_text("MPC exact values", exact=True).first.click()
            label = page.locator("label").filter(has_text=re.compile(r"^R u =$")).first
            label.wait_for(timeout=120_000)
            box = page.locator(f'[id="{label.get_attribute("for")}"]')
            # Timed in the page's own clock: the edit (the box's first input event; viser sends
            # the value as it is typed) -> the first DOM change that leaves the table's rows
            # different (no Playwright round trip inside the interval).
            page.evaluate(WATCH_JS, label.get_attribute("for"))
            for i in range(samples):
                page.evaluate("() => { window.__t0 = null; window.__t1 = null; "
                              "window.__before = window.__rows(); }")
                stamps.clear()
                wanted[0] = 10.0 + i
                box.fill(f"{10.0 + i:g}", timeout=120_000)
                box.press("Enter")
                page.wait_for_function("() => window.__t1 !== null", timeout=120_000)
                t0, t1 = page.evaluate("() => [performance.timeOrigin + window.__t0, "
                                       "performance.timeOrigin + window.__t1]")
                out.append((t1 - t0) / 1e3)
                stages.append(_stages(t0 / 1e3, dict(stamps), t1 / 1e3))
            page_errors.check(f"the {name} page")  # a page error fails the benchmark
            browser.close()
    finally:
        dash.stop()
    ms = np.asarray(out) * 1e3
    where = {f"{k} p50 (ms)": round(float(np.nanmedian([st.get(k, np.nan) for st in stages])))
             for k in STAGES}
    return {"preset": name, "samples": samples, "p50 (ms)": round(float(np.percentile(ms, 50))),
            "p95 (ms)": round(float(np.percentile(ms, 95))), "max (ms)": round(float(ms.max())),
            **where}


STAGES = ("page -> server", "settle", "proposed -> preview queued", "preview run",
          "published -> table sent", "table -> page shows it")
"""Where the time from an edit to the page's new preview table goes (each sample's stages add
up to its latency): the box's value on its way to the server's callback; the panel's wait
before it proposes the edit (a number box's ``settle_s``); the proposal until the render loop
hands the config to the preview worker; the worker's whole run; the published result until the
render loop writes the table; the table's message until the page's DOM shows it."""


def _stamp_stages(dash: Any) -> tuple[dict[str, float], list[float]]:
    """Wrap the dashboard's hand-over points so that each records (once per edit, wall clock,
    the page's clock too) when the edit of ``mpc.r[0]`` to ``wanted[0]`` passed it."""
    from uuv_dash.dashboard import tune_panel

    stamps: dict[str, float] = {}
    wanted = [math.nan]

    def stamp(key: str) -> None:
        stamps.setdefault(key, time.time())

    record, propose, submit = dash.panels._record, dash.runner.propose, dash.tune.preview.submit
    published, table = dash.tune.preview.on_publish, tune_panel.metrics_markdown

    def _record(b: Any, client: Any, value: Any) -> None:
        if client is not None and b.paths == ("mpc.r[0]",):
            stamp("received")
        record(b, client, value)

    def _propose(values: Any) -> Any:
        if values.get("mpc.r[0]") == wanted[0]:
            stamp("proposed")
        return propose(values)

    def _submit(cfg: Any) -> int:
        if cfg.mpc.r[0] == wanted[0]:
            stamp("submitted")
        return submit(cfg)

    def _published() -> None:
        latest = dash.tune.preview.latest()
        if latest is not None and latest.cfg.mpc.r[0] == wanted[0]:
            stamp("published")
        if published is not None:
            published()

    def _table(current: Any, base: Any = None, pending: bool = False) -> str:
        if current is not None and not pending and current.cfg.mpc.r[0] == wanted[0]:
            stamp("table")
        return table(current, base, pending)

    dash.panels._record = _record
    dash.runner.propose = _propose
    dash.tune.preview.submit = _submit
    dash.tune.preview.on_publish = _published
    tune_panel.metrics_markdown = _table
    return stamps, wanted


def _stages(t0: float, stamps: dict[str, float], t1: float) -> dict[str, float]:
    """One sample's :data:`STAGES` (ms) from the page's input (``t0``) and table change
    (``t1``) and the server's stamps, all wall clock (one machine, one clock)."""
    points = [t0, *(stamps.get(k, math.nan) for k in ("received", "proposed", "submitted",
                                                       "published", "table")), t1]
    return {k: (b - a) * 1e3 for k, a, b in zip(STAGES, points[:-1], points[1:], strict=True)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--window", type=float, default=5.0, help="s of pacing per turn")
    parser.add_argument("--rounds", type=int, default=3, help="turns of the three conditions")
    parser.add_argument("--samples", type=int, default=20, help="latency samples per preset")
    parser.add_argument("--page", action="store_true",
                        help="also measure in headless Chromium (needs playwright)")
    args = parser.parse_args()
    compile_kernels()
    info = machine_info()
    print(f"{info['cpu_model']}, {info['logical_cores']} cores, "
          f"load {info['load_average_at_start']}")
    rows = [latency(preset(name), args.samples) for name in ("spiral", "polyline")]
    print(table("Preview latency (submit -> result published), a live run paced at x1 beside it",
                [(k, k) for k in rows[0]], rows))
    if args.page:
        for name in ("spiral", "polyline"):
            rows = [page_latency(name, args.samples)]
            print(table("Preview latency in the page (an edit of R u -> the table shows the "
                        "new run)", [(k, k) for k in rows[0]], rows), flush=True)
    rows = pace(preset("spiral"), args.window, args.rounds)
    print(table(f"Simulation thread pace at x{SPEED:g} while previews run back to back",
                [(k, k) for k in rows[0]], rows))


if __name__ == "__main__":
    main()
