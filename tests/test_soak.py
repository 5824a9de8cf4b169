"""Soak: the whole dashboard at maximum speed with two headless Chromium pages tuning at random.

One in-process dashboard (viser on 127.0.0.1, any free port) runs the spiral preset as fast as
it can while two browser pages drag sliders with the keyboard, type numbers (some out of range),
open folders, pick dropdown entries and press Play / Pause / Step / Reset. Every second the soak
records the process's resident memory, its thread count and the simulation's progress.

Promises checked at any machine speed (``test_soak_short``, the default run):

* memory is flat after warm-up (growth below a generous bound), and so is the thread count;
* the render loop never raises and no page reports a JavaScript error;
* the simulation and render threads, the server and both pages are alive at the end;
* every edit the pages sent was committed, and either applied (it is the running config at
  the end) or refused with the ConfigError's reason; every command the pages sent was applied;
* every page made changes it waited for until they were running (a typed weight, at least one
  per page), so the run does not pass on pages that never got through.

Nothing in the short soak is counted against the clock: on a slow machine it does fewer random
actions, and waits longer for the ones it checks. How fast the loop runs, and whether that rate
decays, is measured in the long soak only (``calib_every_s``): every so often the tuning stops
for a few seconds and the spiral preset is reloaded at maximum speed with both pages still
attached, and the simulation thread's CPU time per step in late windows is compared with early
ones, the best of each half (steps per wall second are reported, not asserted).

``test_soak_short`` (45 s of soak once the pages have loaded) runs by default;
``test_soak_long`` is ``slow``: run it with ``pytest -m slow tests/test_soak.py``
(``SOAK_SECONDS``, default 600), or ``python -m benchmarks.soak --minutes 15`` for a JSON report.
"""

from __future__ import annotations

import contextlib
import io
import os
import random
import statistics
import threading
import time
from collections import Counter, deque
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from pagewatch import CHROMIUM, PageErrors, launch
from support import PATIENCE, extra, poll, type_into

from uuv_dash.config import get_path

ROOT = Path(__file__).resolve().parents[1]
PRESETS = ROOT / "presets"
MB = 1024 * 1024
TIMEOUT_MS = int(PATIENCE * 1000) // 4
"""One random gesture (an element can re-render under the pointer: then the page could not)."""
LOAD_MS = int(3 * PATIENCE * 1000)
"""The first load of a page: plotly, the scene and every widget in software WebGL."""
WEIGHTS = (("Q x =", "mpc.q[0]"), ("Q y =", "mpc.q[1]"), ("Q psi =", "mpc.q[3]"),
           ("R u =", "mpc.r[0]"), ("R v =", "mpc.r[1]"), ("R r =", "mpc.r[3]"))
"""Number boxes of the MPC folder whose every positive value is legal: the checked edits."""


def _chromium_rss(pid: int) -> float:
    """Resident memory (MB) of the browser processes started by this process."""
    import psutil

    total = 0
    for child in psutil.Process(pid).children(recursive=True):
        with contextlib.suppress(psutil.Error):
            if "chrom" in child.name():
                total += child.memory_info().rss
    return total / MB


def _thread_cpu(proc: Any, thread: threading.Thread | None) -> float:
    """CPU seconds one thread of this process has used (0 if it is gone)."""
    if thread is None or thread.native_id is None:
        return 0.0
    for t in proc.threads():
        if t.id == thread.native_id:
            return float(t.user_time + t.system_time)
    return 0.0


class Ledger:
    """What the dashboard did with what the pages sent, recorded by wrapping the runner's entry
    points on this dashboard only: every proposal (accepted, or refused with its ConfigError)
    and every command."""

    COMMANDS = ("play", "pause", "step", "reset", "set_speed", "set_comparison", "load_config")

    def __init__(self, runner: Any) -> None:
        from uuv_dash.config import ConfigError

        self.lock = threading.Lock()
        self.accepted = 0
        self.refused: list[tuple[str, str]] = []
        """(path, message) of each refused proposal."""
        self.commands: Counter[str] = Counter()
        self.events: deque[tuple[float, str]] = deque(maxlen=500)
        """(monotonic time, what): the latest proposals, commands and values from the pages,
        for a failure to tell what happened to an edit."""
        propose = runner.propose

        def recording_propose(values: Any) -> Any:
            try:
                new = propose(values)
            except ConfigError as err:
                with self.lock:
                    self.refused.append((err.path, err.message))
                    self.events.append((time.monotonic(), f"refused {values}: {err}"))
                raise
            with self.lock:
                self.accepted += 1
                self.events.append((time.monotonic(), f"accepted {values}"))
            return new

        runner.propose = recording_propose
        for name in self.COMMANDS:
            setattr(runner, name, self._counting(name, getattr(runner, name)))

    def _counting(self, name: str, real: Callable[..., Any]) -> Callable[..., Any]:
        def recording(*args: Any, **kwargs: Any) -> Any:
            with self.lock:
                self.commands[name] += 1
                self.events.append((time.monotonic(), f"command {name}"))
            return real(*args, **kwargs)

        return recording

    def watch_pages(self, panels: Any) -> None:
        """Also log every value a page sends (``Panels._record``, on this dashboard only)."""
        record = panels._record

        def recording(binding: Any, client: Any, value: Any) -> None:
            if client is not None:
                with self.lock:
                    self.events.append((time.monotonic(), f"page sent {binding.key} = "
                                        f"{value!r} (widget: {binding.handle.value!r})"))
            record(binding, client, value)

        panels._record = recording

    def since(self, start: float) -> list[str]:
        with self.lock:
            return [f"{t - start:+.2f} s {what}" for t, what in self.events if t >= start]


def settled(dash: Any) -> bool:
    """No edit waiting to be committed, no command queued, the latest config running."""
    runner = dash.runner
    return (not dash.panels._edits and runner._commands.empty()
            and runner.snapshot().cfg is runner.latest_config())


class Tuner:
    """Random GUI actions on one page; counts what it did and what the page could not do."""

    KEYS = ("ArrowRight", "ArrowLeft", "ArrowUp", "ArrowDown", "PageUp", "PageDown", "Home")
    FOLDERS = ("SMC", "Limits", "Plant", "MPC")

    def __init__(self, page: Any, rng: random.Random, name: str = "page",
                 ledger: Ledger | None = None) -> None:
        self.page, self.rng, self.name, self.ledger = page, rng, name, ledger
        self.done: Counter[str] = Counter()
        self.checked: list[tuple[str, float]] = []
        """Edits this page waited for until they were running: (path, value)."""
        self._sent: deque[tuple[float, Any]] = deque(maxlen=300)
        self._names: dict[str, str] = {}

    def listen(self, dash: Any) -> None:
        """Keep the page's latest messages to its server (its websocket lives in a worker,
        whose frames Playwright reports), for a failed checked edit to show (:meth:`sent`)."""
        self._names = {b.handle._impl.uuid: f"{b.key}{'' if b.throttled else ' (box)'}"
                       for b in dash.panels.bindings}
        self.page.on("websocket", lambda ws: ws.on(
            "framesent", lambda payload: self._sent.append((time.monotonic(), payload))))

    def sent(self, n: int, start: float) -> list[str]:
        """The page's last ``n`` messages to its server, decoded, other than its camera's."""
        import msgpack

        out = []
        for t, payload in list(self._sent)[-n:]:
            try:
                msg = msgpack.unpackb(payload if isinstance(payload, bytes)
                                      else payload.encode(), strict_map_key=False)
            except Exception:  # not msgpack
                msg = payload[:120]
            if isinstance(msg, dict) and msg.get("type") == "ViewerCameraMessage":
                continue
            if isinstance(msg, dict) and "uuid" in msg:
                msg["uuid"] = self._names.get(msg["uuid"], msg["uuid"])
            out.append(f"{t - start:+.2f} s {msg!r}"[:300])
        return out

    def _pick(self, selector: str) -> Any | None:
        items = self.page.locator(f"{selector} >> visible=true")
        n = items.count()
        return items.nth(self.rng.randrange(n)) if n else None

    def slider(self) -> None:
        thumb = self._pick("[role=slider]")
        if thumb is not None:
            thumb.focus(timeout=TIMEOUT_MS)
            for _ in range(self.rng.randint(1, 4)):
                self.page.keyboard.press(self.rng.choice(self.KEYS))

    def number(self) -> None:
        box = self._pick("input.mantine-NumberInput-input")
        if box is not None:
            r = self.rng.random()
            value = (self.rng.choice(["-5", "0", "1e12", "abc"]) if r < 0.15
                     else f"{10 ** self.rng.uniform(-2, 3):.4g}")
            box.fill(value, timeout=TIMEOUT_MS)
            box.press("Enter", timeout=TIMEOUT_MS)

    def select(self) -> None:
        box = self._pick("input.mantine-Select-input")
        if box is not None:
            box.click(timeout=TIMEOUT_MS)
            option = self._pick("[role=option]")
            if option is not None:
                option.click(timeout=TIMEOUT_MS)
            else:
                self.page.keyboard.press("Escape")

    def folder(self) -> None:
        self.page.get_by_text(self.rng.choice(self.FOLDERS), exact=True).first.click(
            timeout=TIMEOUT_MS)

    def button(self) -> None:
        name = self.rng.choice(["Play", "Play", "Play", "Pause", "Step", "Reset"])
        self.page.get_by_role("button", name=name, exact=True).click(timeout=TIMEOUT_MS)

    def checked_edit(self, dash: Any) -> None:
        """Type a new legal weight into an MPC box and wait until the simulation runs it.

        Waits (generously) for the dashboard to settle first, so that no earlier edit or
        preset load can replace the value before it is seen running."""
        runner = dash.runner
        poll("the dashboard to settle before a checked edit", lambda: settled(dash))
        label, path = self.rng.choice(WEIGHTS)
        box = self.page.get_by_label(label, exact=True)
        if not box.is_visible():  # the random tuning may have closed the folders
            exact = self.page.get_by_text("MPC exact values", exact=True).first
            if not exact.is_visible():
                self.page.get_by_text("MPC", exact=True).first.click()
                exact.wait_for(state="visible")
            if not box.is_visible():
                exact.click()
            box.wait_for(state="visible")
        current = get_path(runner.latest_config(), path)
        value = current
        while abs(value - current) <= 1e-6 * current:
            value = float(f"{10 ** self.rng.uniform(-1, 3):.4g}")
        start = time.monotonic()
        type_into(box, f"{value:g}")
        box.press("Enter")
        try:
            poll(f"{self.name}: {label} = {value:g} running ({path})",
                 lambda: abs(get_path(runner.snapshot().cfg, path) - value) <= 1e-9 * value)
        except AssertionError as err:  # say what became of the value
            try:
                shown = repr(box.input_value(timeout=10_000))
            except Exception as exc:  # a page that cannot answer is news too
                shown = f"unreadable ({exc.__class__.__name__})"
            log = self.ledger.since(start - 5.0) if self.ledger is not None else []
            log += ["the page's last messages to the server:", *self.sent(40, start)]
            raise AssertionError(
                f"{err}; it was {current:g} before; the box shows {shown}; running "
                f"{get_path(runner.snapshot().cfg, path):g}, latest "
                f"{get_path(runner.latest_config(), path):g}; pending edits "
                f"{sorted(dash.panels._edits)}; from 5 s before the typing on:\n"
                + "\n".join(log)) from None
        self.checked.append((path, value))
        self.done["checked edit"] += 1

    def act(self) -> None:
        kind = self.rng.choices(["slider", "number", "select", "folder", "button"],
                                weights=[4, 4, 1, 1, 3])[0]
        try:
            getattr(self, kind)()
            self.done[kind] += 1
        except Exception as err:  # an element moved or closed under the pointer: not a failure
            self.done[f"{kind} (page could not)"] += 1
            if "Target page, context or browser has been closed" in str(err):
                raise


def run_soak(duration_s: float, *, clients: int = 2, seed: int = 0,
             warmup_s: float | None = None, rates: bool = True,
             calib_every_s: float | None = None, calib_len_s: float = 3.0,
             sample_s: float = 1.0, check_every: int = 5,
             log: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Run the soak for ``duration_s`` wall seconds and return its measurements.

    ``rates``: pause the tuning for a calibration window every ``calib_every_s`` (the long
    soak's step-rate measurement); off, nothing is timed. Each page starts with a checked edit
    (:meth:`Tuner.checked_edit`) and makes one again every ``check_every`` of its turns.
    """
    import psutil
    from playwright.sync_api import sync_playwright

    from uuv_dash import config as conf
    from uuv_dash.dashboard.server import Dashboard
    from uuv_dash.presets import load_preset

    warmup_s = min(60.0, 0.3 * duration_s) if warmup_s is None else warmup_s
    calib_every_s = max(10.0, duration_s / 12) if calib_every_s is None else calib_every_s
    spiral = conf.with_values(load_preset("spiral", PRESETS), {"sim.duration": 1e5})
    proc = psutil.Process()
    with contextlib.redirect_stdout(io.StringIO()):
        dash = Dashboard(spiral, preset="spiral", presets_dir=PRESETS, host="127.0.0.1", port=0,
                         speed=None, playing=True)
    ledger = Ledger(dash.runner)
    ledger.watch_pages(dash.panels)
    dash.start()
    samples: list[dict[str, float]] = []
    calibrations: list[dict[str, float]] = []
    steps_total, last_steps, last_run, sim_total, last_t = 0, 0, -1, 0.0, 0.0
    versions0 = dash.runner.snapshot().cfg_version

    def sample(now: float) -> None:
        nonlocal steps_total, last_steps, last_run, sim_total, last_t
        snap = dash.runner.snapshot()
        steps, same_run = snap.main.steps, snap.run_id == last_run and snap.t >= last_t
        steps_total += steps - last_steps if same_run else steps
        sim_total += snap.t - last_t if same_run else snap.t
        last_steps, last_run, last_t = steps, snap.run_id, snap.t
        samples.append({"t": now, "rss_mb": proc.memory_info().rss / MB,
                        "threads": proc.num_threads(), "py_threads": threading.active_count(),
                        "steps": steps_total, "sim_s": sim_total,
                        "chromium_mb": _chromium_rss(proc.pid),
                        "clients": len(dash.server.get_clients())})

    def calibrate(now: float) -> None:
        runner = dash.runner
        runner.load_config(spiral, preset="spiral")
        runner.set_comparison(None)
        runner.set_speed(None)
        runner.play()
        snap = poll("the calibration reload", lambda: s if (s := runner.snapshot()).cfg is spiral
                    and s.playing and s.main.steps > 0 else None)
        sim_thread, render_thread = runner._thread, dash._thread
        s0, w0, run0 = snap.main.steps, time.monotonic(), snap.run_id
        c0, r0 = _thread_cpu(proc, sim_thread), _thread_cpu(proc, render_thread)
        time.sleep(calib_len_s)
        snap = runner.snapshot()
        wall = time.monotonic() - w0
        cpu = _thread_cpu(proc, sim_thread) - c0
        if snap.run_id == run0 and snap.playing and cpu > 0:
            # Steps per wall second depend on what else the machine runs; steps per CPU
            # second of the simulation thread measure the loop's own cost.
            calibrations.append({"t": now, "steps_per_s": (snap.main.steps - s0) / wall,
                                 "steps_per_cpu_s": (snap.main.steps - s0) / cpu,
                                 "render_cpu_share": (_thread_cpu(proc, render_thread) - r0)
                                 / wall})

    result: dict[str, Any] = {}
    try:
        with sync_playwright() as p:
            browser = launch(p)
            tuners = []
            # Every page is watched from before its first navigation: an error while it
            # loads counts as much as one while it tunes.
            page_errors = PageErrors()
            for i in range(clients):
                ctx = page_errors.watch(browser.new_context(viewport={"width": 1000,
                                                                      "height": 700}))
                ctx.set_default_timeout(PATIENCE * 1000)
                page = ctx.new_page()
                tuner = Tuner(page, random.Random(seed * 100 + i), name=f"page {i}",
                              ledger=ledger)
                tuner.listen(dash)  # before the page opens its websocket
                page.goto(f"http://127.0.0.1:{dash.port}", timeout=LOAD_MS)
                page.get_by_text("Np", exact=True).first.wait_for(timeout=LOAD_MS)
                # The first plotly payload and scene take a while in software WebGL: the page is
                # ready once a button responds.
                page.get_by_role("button", name="Play", exact=True).click(timeout=LOAD_MS)
                tuners.append(tuner)
            poll(f"{clients} clients", lambda: len(dash.server.get_clients()) >= clients)
            for tuner in tuners:  # whatever the machine's speed, every page gets through
                tuner.checked_edit(dash)
            start = time.monotonic()
            next_sample, turn = start, 0
            next_calib = start + warmup_s if rates else float("inf")
            while (now := time.monotonic()) - start < duration_s:
                if now >= next_sample:
                    sample(now - start)
                    next_sample += sample_s
                    if log and len(samples) % 30 == 0:
                        s = samples[-1]
                        log(f"{s['t']:6.0f} s  rss {s['rss_mb']:6.1f} MB  threads "
                            f"{s['threads']:3.0f}  steps {s['steps']:8.0f}  clients "
                            f"{s['clients']:.0f}  chromium {s['chromium_mb']:6.0f} MB")
                if now >= next_calib:
                    calibrate(now - start)
                    next_calib += calib_every_s
                    continue
                tuner = tuners[turn % len(tuners)]  # the pages take turns
                if (turn // len(tuners)) % check_every == check_every - 1:
                    tuner.checked_edit(dash)
                else:
                    tuner.act()
                turn += 1
            # Whatever was sent must now be worked off: committed edits, applied commands.
            poll("the dashboard to settle after the tuning", lambda: settled(dash))
            sample(time.monotonic() - start)
            page_errors.flush()
            result = {
                "duration_s": time.monotonic() - start, "clients": clients,
                "warmup_s": warmup_s, "samples": samples, "calibrations": calibrations,
                "actions": sum((t.done for t in tuners), Counter()),
                "actions_per_page": [sum(v for k, v in t.done.items() if "could not" not in k)
                                     for t in tuners],
                "checked_per_page": [len(t.checked) for t in tuners],
                "accepted": ledger.accepted, "refused": list(ledger.refused),
                "commands": dict(ledger.commands), "settled": settled(dash),
                "page_errors": list(page_errors.errors),
                "config_versions": dash.runner.snapshot().cfg_version - versions0,
                "clients_at_end": len(dash.server.get_clients()),
                "pages_open": sum(not t.page.is_closed() for t in tuners),
                "runner_alive": dash.runner.alive,
                "render_alive": dash._thread is not None and dash._thread.is_alive(),
                "render_errors": dash.render_errors,
            }
            browser.close()
    finally:
        dash.stop()
    return result


def summarize(r: dict[str, Any]) -> dict[str, Any]:
    """Warm-up-free figures: memory and thread growth, rates early vs late."""
    after = [s for s in r["samples"] if s["t"] >= r["warmup_s"]]
    tail = max(3, len(after) // 10)
    head_rss = statistics.median(s["rss_mb"] for s in after[:tail])
    tail_rss = statistics.median(s["rss_mb"] for s in after[-tail:])
    calib = [c["steps_per_s"] for c in r["calibrations"]]
    per_cpu = [c["steps_per_cpu_s"] for c in r["calibrations"]]
    render = [c["render_cpu_share"] for c in r["calibrations"]]
    k = max(1, len(calib) // 2)
    # Early: the best window of the first half; late: the best of the second half. Load from
    # elsewhere on a shared machine only ever slows a window, so the best of a few is the
    # least disturbed estimate of the loop's cost; a leak or a growing cost slows every late
    # window and still shows.
    span_h = (after[-1]["t"] - after[0]["t"]) / 3600 if len(after) > 1 else float("nan")
    return {
        "wall_s": round(r["duration_s"], 1),
        "rss_after_warmup_mb": round(head_rss, 1), "rss_end_mb": round(tail_rss, 1),
        "rss_growth_mb": round(tail_rss - head_rss, 1),
        "rss_growth_mb_per_h": round((tail_rss - head_rss) / span_h, 1) if span_h else None,
        "rss_max_mb": round(max(s["rss_mb"] for s in r["samples"]), 1),
        "threads_after_warmup": max(s["threads"] for s in after[:tail]),
        "threads_max_after_warmup": max(s["threads"] for s in after),
        "threads_end": after[-1]["threads"],
        "calib_steps_per_s_early": round(max(calib[:k]), 1) if calib else None,
        "calib_steps_per_s_late": round(max(calib[-k:]), 1) if calib else None,
        "calib_steps_per_s_all": [round(c) for c in calib],
        "calib_steps_per_cpu_s_early": round(max(per_cpu[:k]), 1) if calib else None,
        "calib_steps_per_cpu_s_late": round(max(per_cpu[-k:]), 1) if calib else None,
        "calib_steps_per_cpu_s_all": [round(c) for c in per_cpu],
        "render_cpu_share_early": round(statistics.median(render[:k]), 3) if calib else None,
        "render_cpu_share_late": round(statistics.median(render[-k:]), 3) if calib else None,
        "calibrations": len(calib),
        "steps": r["samples"][-1]["steps"],
        "sim_hours": round(r["samples"][-1]["sim_s"] / 3600, 2),
        "chromium_mb_end": round(r["samples"][-1]["chromium_mb"]),
        "actions": dict(r["actions"]), "actions_per_page": r["actions_per_page"],
        "checked_per_page": r["checked_per_page"], "accepted": r["accepted"],
        "refused": len(r["refused"]), "commands": r["commands"],
        "config_versions": r["config_versions"],
        "page_errors": len(r["page_errors"]),
        "render_errors": r["render_errors"],
    }


def check(r: dict[str, Any], s: dict[str, Any], rss_bound_mb: float, rates: bool = True
          ) -> None:
    """The soak's promises; ``rates``: also the step rate's (long soak, calibration windows)."""
    assert r["runner_alive"] and r["render_alive"]
    assert r["clients_at_end"] == r["clients"] and r["pages_open"] == r["clients"]
    assert r["page_errors"] == [], r["page_errors"]
    assert r["render_errors"] == 0, "the render loop raised; see the captured stderr"
    # Every page got changes through, waited for until running (not counted in a time window).
    assert min(r["checked_per_page"]) >= 1, r["actions"]
    assert r["config_versions"] >= sum(r["checked_per_page"]), r["config_versions"]
    # Everything sent was worked off: no edit left uncommitted, no command left queued, the
    # latest accepted config running; every refusal names its reason.
    assert r["settled"], "edits or commands were still pending at the end"
    assert r["accepted"] >= sum(r["checked_per_page"]), r["accepted"]
    assert all(message for _path, message in r["refused"]), r["refused"]
    assert s["rss_growth_mb"] < rss_bound_mb, s
    assert s["threads_end"] <= s["threads_after_warmup"] + 4, s
    if not rates:
        return
    assert s["calibrations"] >= 2, s
    # Same run, same config, same clients: a late window must not cost much more of the
    # simulation thread's own CPU per step. Steps per wall second are only reported: they
    # follow whatever else the shared machine runs (a CI run once saw 1797 -> 815 steps/s
    # while the CPU cost per step moved by a quarter).
    assert s["calib_steps_per_cpu_s_late"] >= 0.6 * s["calib_steps_per_cpu_s_early"], s


needs_browser = pytest.mark.skipif(not CHROMIUM.exists(), reason=f"no Chromium at {CHROMIUM}")


@needs_browser
@pytest.mark.e2e
@pytest.mark.xdist_group("browser")  # never beside the browser tests (see tests/e2e)
def test_soak_short() -> None:
    extra("playwright.sync_api")
    # Nothing timed: how many random actions fit in 45 s is the machine's business.
    r = run_soak(45.0, warmup_s=10.0, rates=False)
    s = summarize(r)
    print(f"\nsoak (short): {s}")
    check(r, s, rss_bound_mb=60.0, rates=False)


@needs_browser
@pytest.mark.e2e
@pytest.mark.slow
@pytest.mark.xdist_group("browser")
def test_soak_long() -> None:
    extra("playwright.sync_api")
    seconds = float(os.environ.get("SOAK_SECONDS", "600"))
    r = run_soak(seconds, log=print)
    s = summarize(r)
    print(f"\nsoak (long): {s}")
    check(r, s, rss_bound_mb=80.0)
