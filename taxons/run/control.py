"""What stops a session and when it reports: the signal handlers (:class:`StopRequest`) and
the pace of progress lines without a terminal (:class:`ProgressLines`), for ``taxons start``
and a campaign's runs alike."""

from __future__ import annotations

import os
import signal
import sys
import time
from collections.abc import Callable

__all__ = ["ProgressLines", "StopRequest"]


class StopRequest:
    """SIGINT and SIGTERM ask a session to stop after its generation in flight; a second one
    ends the process at once (exit 128 + the signal: the store is safe to kill).

    Call it as ``should_stop``; :meth:`install` and :meth:`restore` put the handlers in
    place and back.
    """

    def __init__(self) -> None:
        self.signal: int | None = None
        self._saved: dict = {}
        #: what the generation in flight has still to do, said with the stop ("and its
        #: training (about 40 s)"), or nothing
        self.note: Callable[[], str] = lambda: ""

    def __call__(self) -> bool:
        return self.signal is not None

    def _handle(self, signum: int, frame: object) -> None:
        if self.signal is not None:
            os._exit(128 + signum)
        self.signal = signum
        print(
            f"\n{signal.Signals(signum).name}: stopping after this generation{self.note()} "
            "(again to stop at once)",
            file=sys.stderr,
            flush=True,
        )

    def install(self) -> None:
        self._saved = {s: signal.signal(s, self._handle) for s in (signal.SIGINT, signal.SIGTERM)}

    def restore(self) -> None:
        for s, handler in self._saved.items():
            signal.signal(s, handler)
        self._saved = {}


class ProgressLines:
    """When a session without a terminal (a log file, a pipe) writes a progress line: every
    ``generations / LINES`` generations, at the last, and at least every ``SECONDS``; the
    rule of ``taxons start`` and of a campaign's run logs alike."""

    LINES = 20
    SECONDS = 60.0

    def __init__(self, generations: int):
        self.generations = generations
        self.every = max(1, generations // self.LINES)
        self.last = time.monotonic()

    def due(self, done: int) -> bool:
        """Whether a line is due after ``done`` generations in all (and, if so, it is
        counted as written)."""
        now = time.monotonic()
        if done % self.every and done != self.generations and now - self.last < self.SECONDS:
            return False
        self.last = now
        return True

