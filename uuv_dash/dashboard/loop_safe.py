"""Make viser's "new message" wake-up safe to raise from our threads.

viser 1.1's ``AsyncMessageBuffer.push`` calls ``asyncio.Event.set()`` on whatever thread pushed
the message, and only then schedules the same call on the server's event loop. ``asyncio.Event``
is not thread-safe: ``set()`` iterates the event's waiters while the loop thread may be adding or
removing one (every websocket window generator waits on this event), which raised
``RuntimeError: deque mutated during iteration`` in our render thread during a soak, and it
resolves the loop's futures from a foreign thread. Every widget, scene and plot update the
render loop and the GUI callbacks make goes through ``push``.

:func:`install` gives every message buffer created afterwards a :class:`LoopSafeEvent`, whose
``set()`` off the loop thread only schedules the set on the loop (which ``push`` also does, so
no wake-up is lost); on the loop thread it is the plain ``asyncio.Event.set``. Nothing in viser
reads the event synchronously, so the deferred flag changes no behaviour. Call it before the
``ViserServer`` is created: the buffers take their event when they are built.
"""

from __future__ import annotations

import asyncio
import contextlib
import threading
from typing import Any

_INSTALLED = False
_LOCK = threading.Lock()


class LoopSafeEvent(asyncio.Event):
    """An ``asyncio.Event`` owned by ``loop`` that any thread may ``set()``."""

    def __init__(self, loop: asyncio.AbstractEventLoop) -> None:
        super().__init__()
        self._owner = loop

    def set(self) -> None:
        try:
            running = asyncio.get_running_loop()
        except RuntimeError:
            running = None
        if running is self._owner or self._owner.is_closed():
            # On the loop thread, or after the loop is gone (no waiters left to race with).
            super().set()
            return
        with contextlib.suppress(RuntimeError):  # closed between the check and the call
            self._owner.call_soon_threadsafe(super().set)


def install() -> bool:
    """Patch viser's message buffers to use :class:`LoopSafeEvent`; True if patched.

    Idempotent. Returns False (and changes nothing) if this viser has no such buffer, so a
    future viser that reorganises its internals still runs, merely without the guard.
    """
    global _INSTALLED
    with _LOCK:
        if _INSTALLED:
            return True
        try:
            from viser.infra._async_message_buffer import AsyncMessageBuffer
        except ImportError:
            return False
        fields = getattr(AsyncMessageBuffer, "__dataclass_fields__", {})
        if "message_event" not in fields or "event_loop" not in fields:
            return False
        original = AsyncMessageBuffer.__init__

        def init_loop_safe(self: Any, *args: Any, **kwargs: Any) -> None:
            original(self, *args, **kwargs)
            if type(self.message_event) is asyncio.Event:
                self.message_event = LoopSafeEvent(self.event_loop)

        AsyncMessageBuffer.__init__ = init_loop_safe  # type: ignore[method-assign]
        _INSTALLED = True
        return True
