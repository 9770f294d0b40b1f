"""Ctrl-C and SIGTERM during training: a flag the loop checks between steps."""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from typing import Any

__all__ = ["StopRequest"]


class StopRequest:
    """Ctrl-C / SIGTERM set a flag the loop checks between steps; a second Ctrl-C aborts."""

    def __init__(self) -> None:
        self.requested: str | None = None

    def __call__(self, signum: int, _frame: Any) -> None:
        if self.requested is not None and signum == signal.SIGINT:
            raise KeyboardInterrupt
        self.requested = signal.Signals(signum).name

    @contextmanager
    def installed(self):
        if threading.current_thread() is not threading.main_thread():
            yield self
            return
        previous = {s: signal.signal(s, self) for s in (signal.SIGINT, signal.SIGTERM)}
        try:
            yield self
        finally:
            for s, handler in previous.items():
                signal.signal(s, handler)

    def guard(self, items: Iterable[Any]) -> Iterator[Any]:
        """``items``, ending quietly when fetching fails after a stop was requested (a terminal's
        Ctrl-C reaches the DataLoader workers too, and a dead worker fails the next fetch)."""
        iterator = iter(items)
        while True:
            try:
                item = next(iterator)
            except StopIteration:
                return
            except RuntimeError:
                if self.requested is not None:
                    return
                raise
            yield item
