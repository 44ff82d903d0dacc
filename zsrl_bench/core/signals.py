"""Stopping on Ctrl-C and SIGTERM: one exception for both, and a place to install handlers.

Slurm preempts with SIGTERM and a terminal's Ctrl-C sends SIGINT; both become
:class:`Interrupted`, a ``KeyboardInterrupt`` that knows its signal, so every ``except
KeyboardInterrupt`` path (the trainer's "interrupted" record, the CLI's exit code) handles both,
and the process exits with 128 + the signal number (130, 143) as a shell expects.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class Interrupted(KeyboardInterrupt):
    """A stop signal; ``exit_code`` is 128 + its number; ``message`` what was stopped."""

    def __init__(self, signum: int, message: str = "") -> None:
        super().__init__(message)
        self.signum = signum
        self.message = message

    @property
    def exit_code(self) -> int:
        return 128 + self.signum

    @property
    def name(self) -> str:
        return signal.Signals(self.signum).name


def _raise(signum: int, frame: Any) -> None:
    raise Interrupted(signum)


@contextmanager
def handling(handler: Callable[[int, Any], None] = _raise) -> Iterator[None]:
    """Within the block, SIGINT and SIGTERM call ``handler`` (default: raise
    :class:`Interrupted`); the previous handlers come back after. Only the main thread can
    install handlers: elsewhere the block runs with the process's handlers as they are."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {s: signal.signal(s, handler) for s in STOP_SIGNALS}
    try:
        yield
    finally:
        for s, old in previous.items():
            signal.signal(s, old)


class StopFlag:
    """A handler that only notes the signal, for loops that stop at a safe point (between two
    updates or environment steps, never inside a file write): ``check()`` raises
    :class:`Interrupted` once a signal came."""

    def __init__(self) -> None:
        self.signum: int | None = None

    def __call__(self, signum: int, frame: Any) -> None:
        self.signum = self.signum or signum

    def check(self) -> None:
        if self.signum is not None:
            raise Interrupted(self.signum)
