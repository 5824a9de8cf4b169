"""What the browser test modules share: one headless Chromium per module, and a watch on every
page's JavaScript errors that fails the test on any of them.

Every browser context a test uses comes from the ``contexts`` fixture, which watches it
(``pagewatch.PageErrors``) before any of its pages navigates; after the test body, every
error a page reported (an uncaught exception, an unhandled rejection, a ``console.error``)
fails the test, whatever else it asserted.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any

import pytest
from pagewatch import PageErrors, launch
from support import extra


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    sync_api = extra("playwright.sync_api")
    with sync_api.sync_playwright() as p:
        b = launch(p)
        yield b
        b.close()


@pytest.fixture(autouse=True)
def page_errors() -> PageErrors:
    """The errors of every page the test opens (checked after the test body)."""
    return PageErrors()


@pytest.fixture
def contexts(browser: Any, page_errors: PageErrors) -> Iterator[Callable[..., Any]]:
    """``contexts(**options)``: a new browser context, watched before its first page exists;
    whatever is still open is closed after the test."""
    made: list[Any] = []

    def new(**options: Any) -> Any:
        context = page_errors.watch(browser.new_context(**options))
        made.append(context)
        return context

    yield new
    for context in made:
        context.close()


@pytest.fixture
def dash() -> Iterator[Any]:
    """The browser tests' dashboard (``test_browser.start_dashboard``'s default); a module
    that needs another run defines its own."""
    from test_browser import start_dashboard

    d = start_dashboard()
    yield d
    d.stop()


@pytest.hookimpl(wrapper=True)
def pytest_runtest_call(item: pytest.Item) -> Any:
    try:
        return (yield)
    finally:
        errors = getattr(item, "funcargs", {}).get("page_errors")
        if errors is not None:
            errors.check(f"the pages of {item.name}")
