"""The tuning sliders without a browser: the typical-range and log mapping of a field, and the
coalescing of a drag into a few proposals with the last value applied (render-loop clock)."""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

from uuv_dash import config
from uuv_dash.config import RunConfig, path_meta
from uuv_dash.dashboard.widgets import Mapped, typical

CARD_PATHS = ([f"mpc.q[{i}]" for i in range(4)] + [f"mpc.r[{i}]" for i in range(4)]
              + [f"smc.{f}[{i}]" for f in ("lam", "k", "gamma") for i in range(4)]
              + [f"limits.{p}nu_{e}[{i}]" for p in ("", "d") for e in ("min", "max")
                 for i in range(4)])


@pytest.fixture(scope="module")
def dash() -> Iterator[Any]:
    from uuv_dash.dashboard.server import Dashboard

    d = Dashboard(RunConfig(), port=0, playing=False)
    d.runner.start()  # no render loop: the test turns Panels.tick by hand
    yield d
    d.stop()


def slider_of(dash: Any, path: str) -> Mapped:
    return next(b for b in dash.panels.bindings if b.paths == (path,) and b.throttled)


@pytest.mark.parametrize("path", CARD_PATHS)
def test_every_card_field_has_a_slider_over_its_typical_range_and_an_exact_box(
        dash: Any, path: str) -> None:
    b = slider_of(dash, path)
    lo, hi, log = typical(path)
    meta = path_meta(path)
    assert meta["lo"] <= lo < hi <= meta["hi"]
    assert b.log == log
    if log:
        assert (b.handle.min, b.handle.max) == pytest.approx((math.log10(lo), math.log10(hi)))
    else:
        assert (b.handle.min, b.handle.max) == pytest.approx((lo, hi))
    # The running value is shown where the slider can show it, and round-trips.
    value = config.get_path(dash.runner.latest_config(), path)
    assert b.from_position(b.read(dash.runner.latest_config())) == pytest.approx(value, rel=1e-3)
    boxes = [x for x in dash.panels.bindings if x.paths == (path,) and not x.throttled]
    assert len(boxes) == 1 and boxes[0].handle.label.endswith(" =")


def test_log_mapping_is_exact_at_decades_and_keeps_four_digits() -> None:
    class Handle:
        min, max, value = -2.0, 3.0, 0.0

    b = Mapped(("mpc.r[0]",), Handle(), float, throttled=True, log=True)
    assert b.from_position(2.0) == 100.0 and b.to_position(100.0) == 2.0
    assert b.from_position(math.log10(20.0)) == 20.0
    assert b.from_position(0.123456) == 1.329
    assert b.proposal(1.0) == {"mpc.r[0]": 10.0}


def test_a_drag_is_coalesced_and_its_last_value_applied(dash: Any) -> None:
    panels, runner = dash.panels, dash.runner
    b = slider_of(dash, "mpc.r[1]")
    proposed: list[dict[str, float]] = []
    propose = runner.propose
    runner.propose = lambda values: (proposed.append(values), propose(values))[1]
    client = object()
    try:
        positions = np.linspace(b.handle.min + 0.5, b.handle.max - 0.5, 120)
        clock = 1000.0 + np.arange(len(positions)) / 60.0  # a 2 s drag at 60 values/s
        for pos, now in zip(positions, clock, strict=True):
            b.handle.value = float(pos)  # the page's value (our own write is ignored ...)
            panels._record(b, client, b.handle.value)  # type: ignore[arg-type]  (... a user's)
            panels.tick(runner.snapshot(), float(now))
        panels.tick(runner.snapshot(), float(clock[-1]) + panels.throttle_s)  # released
    finally:
        runner.propose = propose
    span = clock[-1] - clock[0]
    assert 2 <= len(proposed) <= 2 + math.ceil(span / panels.throttle_s)
    assert len(proposed) < len(positions) / 5
    assert proposed[0] == {"mpc.r[1]": b.from_position(positions[0])}  # the first at once
    last = b.from_position(positions[-1])
    assert proposed[-1] == {"mpc.r[1]": last}  # and the last one, always
    assert runner.latest_config().mpc.r[1] == last


def test_a_log_slider_is_left_where_the_user_put_it_when_its_value_comes_back(
        dash: Any) -> None:
    b = slider_of(dash, "mpc.r[2]")
    position = b.handle.min + 0.3456  # not a decade: its value is rounded to 4 digits
    value = b.from_position(position)
    assert math.log10(value) != position
    b.handle.value = position
    b.show(config.with_values(dash.runner.latest_config(), {"mpc.r[2]": value}))
    assert b.handle.value == position  # the applied value is the one it proposed: not moved
    b.show(config.with_values(dash.runner.latest_config(), {"mpc.r[2]": 10.0}))
    assert b.handle.value == 1.0  # another value (an import, a typed one) moves it


class Client:
    """A page that records the notifications it is sent."""

    def __init__(self) -> None:
        self.notices: list[tuple[str, str]] = []

    def add_notification(self, title: str, body: str, **_: Any) -> None:
        self.notices.append((title, body))


def box_of(dash: Any, path: str) -> Any:
    return next(b for b in dash.panels.bindings if b.paths == (path,) and not b.throttled)


def type_steps(dash: Any, b: Any, client: Client, steps: list[tuple[float, float]],
               start: float, until: float) -> None:
    """The page's box sends each (time, value) as it is typed; the render loop ticks at 30 Hz
    from ``start`` until ``until``."""
    panels, runner = dash.panels, dash.runner
    clock = start
    for at, value in [*steps, (until, None)]:
        while clock < at:
            panels.tick(runner.snapshot(), clock)
            clock += 1 / 30
        if value is not None:
            b.handle.value = value
            panels._record(b, client, value)  # type: ignore[arg-type]
            panels._edits[b.key].stamp = at  # on this test's clock, not the monotonic one


def test_a_value_typed_through_an_illegal_one_is_not_reverted_under_the_keys(
        dash: Any) -> None:
    # "-0.05" typed at a slow pace: the box sends 0 ("-0", which the limit refuses: it must
    # be negative) and is quiet long enough for it to be committed, then -0.05.
    panels, runner = dash.panels, dash.runner
    b, client = box_of(dash, "limits.dnu_min[0]"), Client()
    t0 = 5000.0
    proposals = panels.proposals
    type_steps(dash, b, client, [(t0, 0.0), (t0 + 0.5, -0.05)], start=t0, until=t0 + 0.5)
    assert panels.proposals == proposals + 1  # the 0 was committed (and refused) ...
    assert b.handle.value == -0.05  # ... and its revert did not land between the keys
    type_steps(dash, b, client, [], start=t0 + 0.5, until=t0 + 0.5 + 3 * panels.revert_s)
    assert panels.proposals == proposals + 2
    assert runner.latest_config().limits.dnu_min[0] == -0.05
    assert b.handle.value == -0.05
    assert client.notices == []  # nothing to tell: the value typed is running


def test_a_rejected_value_left_in_the_box_is_reverted_and_told(dash: Any) -> None:
    panels, runner = dash.panels, dash.runner
    b, client = box_of(dash, "limits.dnu_max[1]"), Client()
    running = runner.latest_config().limits.dnu_max[1]
    t0 = 6000.0
    mid = t0 + panels.settle_s + 0.05
    type_steps(dash, b, client, [(t0, -1.0)], start=t0, until=mid)
    assert panels._rejected  # committed and refused ...
    assert b.handle.value == -1.0 and client.notices == []  # ... the user may be typing on
    type_steps(dash, b, client, [], start=mid, until=mid + panels.revert_s + 0.05)
    assert b.handle.value == running
    assert client.notices == [("Change rejected", "limits.dnu_max[1]: must be > 0, got -1")]
    assert runner.latest_config().limits.dnu_max[1] == running
