"""A deadline that counts only the time this process was running, for the pools' hang checks.

A pool takes a worker as hung when its chunk has not come back within a timeout. Counted on the
plain monotonic clock, the time a run spends stopped (Ctrl-Z, SIGSTOP, a suspended container)
counts too: a run resumed after a stop longer than the timeout found every busy worker "hung"
and killed it, though the workers had only been waiting for it to read their results.
"""

from __future__ import annotations

import time

__all__ = ["AwakeDeadline"]


class AwakeDeadline:
    """A budget of ``seconds`` spent only while this process is awake.

    The waits it paces block for at most ``tick`` seconds each (:meth:`wait_time`), so
    successive looks at the clock come at most about ``tick`` apart while the process runs. A
    gap longer than ``tick + slack`` means the process was stopped (or starved), and it counts
    as ``tick + slack`` only. So a stop never spends the budget, and a hang still does: a
    process that waits for a hung worker stays awake and spends a tick each tick.

    Args:
        seconds: the budget; None for none (the waits block with no end, nothing expires).
        tick: the longest a paced wait blocks.
        slack: how late a wait may wake and still count in full (a loaded machine).
    """

    def __init__(self, seconds: float | None, *, tick: float = 1.0, slack: float = 1.0):
        if seconds is not None and seconds < 0:
            raise ValueError(f"a deadline's seconds must be >= 0 or None, got {seconds!r}")
        self.seconds = seconds
        self.tick = tick
        self.slack = slack
        self._spent = 0.0
        self._mark = time.monotonic()

    def _catch_up(self) -> None:
        now = time.monotonic()
        self._spent += min(now - self._mark, self.tick + self.slack)
        self._mark = now

    @property
    def spent(self) -> float:
        """Seconds of the budget spent so far."""
        self._catch_up()
        return self._spent

    @property
    def expired(self) -> bool:
        """Whether the budget is spent (never, without one)."""
        return self.seconds is not None and self.spent >= self.seconds

    def wait_time(self) -> float | None:
        """How long the next wait may block: a tick at most, and no more than is left (0 once
        expired); None without a budget."""
        if self.seconds is None:
            return None
        return max(0.0, min(self.tick, self.seconds - self.spent))
