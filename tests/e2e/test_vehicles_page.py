"""Any vehicle in real headless Chromium: the BlueROV2 Heavy's preset runs in the page with a
thrust line and a status row per thruster, roll and pitch shown and a fault on its eighth
thruster; the vehicle choice switches to the RexROV (its own thruster names everywhere) and back
to the FALCON. Conditions are polled, never slept on; any page error fails the test
(tests/e2e/conftest.py)."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from pagewatch import CHROMIUM
from support import extra, poll
from test_browser import choose, registered_page
from test_tuning import show_tab
from test_view import WIDE, chart_lines, open_folders

extra("playwright.sync_api")
pytestmark = [
    pytest.mark.e2e,
    pytest.mark.xdist_group("browser"),
    pytest.mark.skipif(not CHROMIUM.exists(), reason=f"no Chromium at {CHROMIUM}"),
]
THRUST = "Normalised thrust (|T| > 1: saturation)"


@pytest.fixture
def page(contexts: Any, dash: Any) -> Any:
    return registered_page(contexts, dash, viewport=WIDE)


def drawn_thrust(page: Any, dash: Any, names: tuple[str, ...]) -> bool:
    """The page's thrust chart has exactly ``names`` as its lines, each with samples drawn."""
    lines = chart_lines(page, dash, THRUST)
    if lines is None:
        return False
    main = [label for label in lines if label.startswith("T") and " " not in label]
    return tuple(main) == names and all(lines[n]["finite"] > 2 for n in names)


def rows(page: Any, text: str) -> int:
    """Table cells of the page holding ``text`` (the status panel's tables)."""
    return int(page.locator("td").filter(has_text=text).count())


def running(dash: Any, test: Any) -> Any:
    return poll("the run", lambda: (s := dash.runner.snapshot()).main.steps > 5 and test(s)
                and s)


def test_eight_thrusters_in_the_page_and_a_fault_on_the_eighth(page: Any, dash: Any) -> None:
    choose(page, "Preset", "bluerov2-heavy-spiral")
    snap = running(dash, lambda s: s.preset == "bluerov2-heavy-spiral")
    assert snap.main.thrust.shape[1] == 8
    names = tuple(f"T{i}" for i in range(1, 9))
    poll("a thrust line per thruster drawn", lambda: drawn_thrust(page, dash, names))
    show_tab(page, "Status and preview")  # only the front tab is in the page
    poll("a status row per thruster", lambda: rows(page, "-30.4 .. 30.4") == 8)
    poll("roll and pitch in the status", lambda: rows(page, "roll / pitch now (deg)") == 1)
    poll("the scene's eight arrows", lambda: np.asarray(
        dash.scene.vehicle.thrusters.points).shape == (8, 2, 3))
    points = np.asarray(dash.scene.vehicle.thrusters.points)
    np.testing.assert_allclose(points[:, 0], [u.position for u in snap.cfg.units], atol=1e-6)
    open_folders(page, "Faults")
    choose(page, "Fail thruster", "T8")
    page.get_by_role("button", name="Fail it now", exact=True).click()
    poll("T8 dead in the run", lambda: dash.runner.snapshot().cfg.faults.efficiency ==
         (1.0,) * 7 + (0.0,))
    poll("T8 dead in the status", lambda: page.locator("td").filter(
        has_text="dead").count() == 1)


def test_the_vehicle_choice_switches_vehicles(page: Any, dash: Any) -> None:
    open_folders(page, "Plant")
    choose(page, "Vehicle", "rexrov")
    snap = running(dash, lambda s: s.cfg.vehicle.name == "rexrov")
    assert snap.cfg.vehicle.mass == 1862.87 and len(snap.cfg.units) == 8
    names = tuple(f"T{i}" for i in range(8))  # as uuv_simulator names them
    poll("the RexROV's thrust lines", lambda: drawn_thrust(page, dash, names))
    show_tab(page, "Status and preview")
    poll("its rows", lambda: rows(page, "-1500 .. 1500") == 8)
    show_tab(page, "Live plots")
    choose(page, "Vehicle", "falcon")
    running(dash, lambda s: len(s.cfg.units) == 5 and s.cfg.vehicle.name == "")
    poll("the FALCON's five lines", lambda: drawn_thrust(page, dash,
                                                          tuple(f"T{i}" for i in range(1, 6))))
    show_tab(page, "Status and preview")
    poll("five rows", lambda: rows(page, "-127.5 .. 127.5") == 5)
