"""A value a page sends is the value proposed, whatever the render loop writes meanwhile
(docs/reliability.md, F21): through a real websocket client, with viser's callback pool
stalled as on a starved machine."""

from __future__ import annotations

import asyncio
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import msgpack
import pytest
import viser
from support import poll

from uuv_dash.config import RunConfig
from uuv_dash.dashboard.panels import Panels
from uuv_dash.dashboard.runner import SimRunner

ROOT = Path(__file__).resolve().parents[1]


class StalledPool:
    """viser's callback pool, holding every callback until ``gate`` opens (a machine so busy
    that the pool's threads do not run for a while)."""

    def __init__(self, real: Any) -> None:
        self.real, self.gate = real, threading.Event()

    def submit(self, fn: Callable[..., Any], *args: Any, **kwargs: Any) -> Any:
        def later() -> Any:
            self.gate.wait(60.0)
            return fn(*args, **kwargs)
        return self.real.submit(later)


@pytest.fixture
def panel() -> Iterator[tuple[Panels, SimRunner, viser.ViserServer, StalledPool]]:
    runner = SimRunner(RunConfig(), preset="spiral", speed=None, playing=False)
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    pool = StalledPool(server.gui._thread_executor)
    server.gui._thread_executor = pool  # type: ignore[assignment]
    try:
        yield Panels(server, runner, ROOT / "presets"), runner, server, pool
    finally:
        pool.gate.set()
        server.stop()


def _page(server: viser.ViserServer) -> Any:
    """A websocket client speaking viser's protocol (what a browser's page is to the server)."""
    from websockets.sync.client import connect

    ws = connect(f"ws://127.0.0.1:{server.get_port()}",
                 subprotocols=[f"viser-v{viser.__version__}"])  # type: ignore[list-item]
    # viser counts a page as connected from its first camera report.
    ws.send(msgpack.packb({
        "type": "ViewerCameraMessage", "wxyz": [1.0, 0.0, 0.0, 0.0], "position": [3.0, 3.0, 3.0],
        "image_height": 700, "image_width": 1000, "fov": 1.3, "near": 0.01, "far": 1000.0,
        "look_at": [0.0, 0.0, 0.0], "up_direction": [0.0, 0.0, 1.0]}))
    poll("the page to register", lambda: len(server.get_clients()) == 1)
    return ws


def _send(ws: Any, handle: Any, value: Any) -> None:
    ws.send(msgpack.packb({"type": "GuiUpdateMessage", "uuid": handle._impl.uuid,
                           "updates": {"value": value}}))


def _loop_idle(server: viser.ViserServer) -> None:
    """Wait until viser's event loop has run everything queued before now (the handling of a
    message that has landed included: it runs without yielding to the loop)."""
    loop = server.gui._event_loop
    asyncio.run_coroutine_threadsafe(asyncio.sleep(0), loop).result(timeout=60.0)


def test_a_typed_value_is_proposed_though_the_render_loop_wrote_the_box_first(
        panel: tuple[Panels, SimRunner, viser.ViserServer, StalledPool]) -> None:
    panels, runner, server, pool = panel
    box = next(b for b in panels.bindings if b.key == "mpc.r[0]" and not b.throttled)
    before = runner.latest_config().mpc.r[0]
    with _page(server) as ws:
        _send(ws, box.handle, 107.6)
        poll("the value to land", lambda: box.handle.value == 107.6)
        _loop_idle(server)
        # Another page's edit runs; the render loop mirrors the new config into every widget
        # that is not being edited, before viser's pool has called back about this one.
        runner.propose({"mpc.q[0]": 3.0})
        panels.tick(runner.snapshot(), time.monotonic())
        pool.gate.set()
        poll("the typed value proposed",
             lambda: (panels.tick(runner.snapshot(), time.monotonic() + 10.0),
                      runner.latest_config().mpc.r[0] == 107.6)[1], timeout=10.0)
    assert before != 107.6
    assert box.handle.value == 107.6 and runner.latest_config().mpc.q[0] == 3.0


def test_a_chosen_speed_is_applied_though_the_render_loop_mirrored_the_old_one(
        panel: tuple[Panels, SimRunner, viser.ViserServer, StalledPool]) -> None:
    panels, runner, server, pool = panel
    with _page(server) as ws:
        _send(ws, panels.speed, "x5")
        poll("the choice to land", lambda: panels.speed.value == "x5")
        _loop_idle(server)
        panels._show_run_state(runner.snapshot())  # the render loop's mirror of what runs
        pool.gate.set()
        runner.start()
        poll("x5 running", lambda: runner.snapshot().speed == 5.0, timeout=10.0)
    runner.stop()
