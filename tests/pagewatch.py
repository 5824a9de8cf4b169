"""JavaScript errors of the dashboard's pages, watched from before their first navigation.

Every browser test, the soak and the benchmarks' page scripts open their pages through a
browser context watched here: :meth:`PageErrors.watch` registers on the context, so each page
it opens (a second page, a reload, a page opened by the page) gets a ``pageerror`` listener
(an uncaught exception or an unhandled promise rejection) and a ``console`` listener (every
``console.error``) before it navigates anywhere. An error thrown while the page loads, before
any test code could look, is therefore seen; a listener attached after ``goto`` would miss it.

Playwright's sync API hands events over while the test is inside one of its calls;
:meth:`PageErrors.check` makes one round trip to each open page first, so that nothing the
browser has already reported is left undelivered.

    errors = PageErrors()
    context = errors.watch(browser.new_context())
    page = context.new_page()
    page.goto(url)
    ...
    errors.check()   # AssertionError listing every error, with where it came from

Used by ``tests/e2e/conftest.py`` (the ``page_errors`` fixture, checked after every browser
test), ``tests/test_soak.py`` and ``benchmarks/`` (through ``benchmarks.common.from_tests``).
"""

from __future__ import annotations

import threading
from pathlib import Path
from typing import Any

CHROMIUM = Path("/usr/bin/chromium")
"""Debian's Chromium: the browser every page here runs in (Playwright never downloads one)."""
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
        "--disable-component-update", "--disable-sync", "--no-first-run"]


def launch(playwright: Any) -> Any:
    """Debian's headless Chromium through a started ``sync_playwright()``."""
    return playwright.chromium.launch(executable_path=str(CHROMIUM), headless=True, args=ARGS)


class PageErrors:
    """Every page error and console error of the watched contexts' pages, in order.

    ``errors`` holds one line per error: its kind (``pageerror`` / ``console.error``), the
    page's URL, the message and where it was thrown (the first lines of the stack, or the
    console call's location).
    """

    def __init__(self) -> None:
        self.errors: list[str] = []
        self._lock = threading.Lock()
        self._contexts: list[Any] = []

    def watch(self, context: Any) -> Any:
        """Listen to every page of ``context``, present and future; returns ``context``."""
        self._contexts.append(context)
        context.on("page", self._attach)
        for page in context.pages:
            self._attach(page)
        return context

    def _attach(self, page: Any) -> None:
        page.on("pageerror", lambda exc, page=page: self._pageerror(page, exc))
        page.on("console", lambda msg, page=page: self._console(page, msg))

    def _add(self, line: str) -> None:
        with self._lock:
            self.errors.append(line)

    def _pageerror(self, page: Any, exc: Any) -> None:
        stack = (getattr(exc, "stack", "") or "").splitlines()[1:4]
        where = " | ".join(s.strip() for s in stack)
        self._add(f"pageerror on {page.url}: {getattr(exc, 'message', exc)}"
                  + (f" ({where})" if where else ""))

    def _console(self, page: Any, msg: Any) -> None:
        if msg.type != "error":
            return
        loc = msg.location or {}
        self._add(f"console.error on {page.url}: {msg.text} "
                  f"({loc.get('url', '?')}:{loc.get('lineNumber', '?')})")

    def flush(self) -> None:
        """Deliver the events the browser has sent: one round trip to each open page."""
        for context in self._contexts:
            try:
                pages = list(context.pages)
            except Exception:  # closed
                continue
            for page in pages:
                try:
                    page.evaluate("0")
                except Exception:  # closed or navigating: its events came with the close
                    continue

    def check(self, what: str = "the pages") -> None:
        """Fail (AssertionError) if any watched page has reported an error so far."""
        self.flush()
        with self._lock:
            errors = list(self.errors)
        assert not errors, f"{len(errors)} JavaScript error(s) in {what}:\n" + "\n".join(errors)

    def clear(self) -> None:
        """Forget the errors seen so far (after a test that caused one on purpose)."""
        with self._lock:
            self.errors.clear()
