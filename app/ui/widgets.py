"""Dropdowns that keep a person's pick: the choice and every server-side set happen on viser's
event loop, so a refresh from another thread can never land between the two.
"""

from __future__ import annotations

import asyncio
import traceback
from collections.abc import Callable
from typing import Any


def _print_error(fut: Any) -> None:
    exc = fut.exception()
    if exc is not None:
        traceback.print_exception(exc)


def on_choice(dd: Any, act: Callable[[str], None]) -> None:
    """Run `act(value)` in a worker thread when the person picks a value of `dd`.

    The value is read on viser's event loop the moment the tab's message has set it: read
    later in viser's thread pool, a refresh from another thread (another client saved)
    could already have put the old value back, and the person's choice was lost. Values
    the server sets itself (client_id None) are not choices and are ignored.
    """

    @dd.on_update
    async def _(event: Any) -> None:
        if event.client_id is None:
            return
        value = dd.value
        fut = asyncio.get_running_loop().run_in_executor(None, act, value)
        fut.add_done_callback(_print_error)


def set_dropdown(gui: Any, dd: Any, options: list[str], value: str) -> None:
    """Set a dropdown's options and value on viser's event loop, and wait for it.

    A person's choice is stored and read on that loop too (`on_choice`), so no server
    refresh can land between the two: from another thread it could (the GIL switches
    threads at any bytecode), the callback then read the refresh's value and the choice
    was lost for good, since viser ignores a later pick of a value it already holds.
    """

    def put() -> None:
        dd.options = options
        if value in options:
            dd.value = value

    loop = getattr(gui, "_event_loop", None)
    try:
        on_loop = asyncio.get_running_loop() is loop
    except RuntimeError:
        on_loop = False
    if loop is None or on_loop or not loop.is_running():
        put()
        return

    async def put_async() -> None:
        put()

    try:
        asyncio.run_coroutine_threadsafe(put_async(), loop).result(timeout=30.0)
    except RuntimeError:  # the loop stopped (server shutting down)
        put()
