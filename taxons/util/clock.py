"""A deadline that counts only the time this process was running, for the pools' hang checks.

A pool takes a worker as hung when its chunk has not come back within a timeout. Counted on the
plain monotonic clock, the time a run spends stopped (Ctrl-Z, SIGSTOP, a suspended container)
counts too: a run resumed after a stop longer than the timeout found every busy worker "hung"
and killed it, though the workers had only been waiting for it to read their results.
"""

from __future__ import annotations

import time
from collections.abc import Callable

__all__ = ["AwakeDeadline", "RunQueueWait"]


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
        starved: seconds the processes doing the work have waited for a CPU so far
            (:class:`RunQueueWait`); time they spent so is not spent from the budget, so that
            a loaded machine's slowness is not taken for a hang. A hung process (blocked,
            asleep) waits for no CPU, and still spends it.
    """

    def __init__(
        self,
        seconds: float | None,
        *,
        tick: float = 1.0,
        slack: float = 1.0,
        starved: Callable[[], float] | None = None,
    ):
        if seconds is not None and seconds < 0:
            raise ValueError(f"a deadline's seconds must be >= 0 or None, got {seconds!r}")
        self.seconds = seconds
        self.tick = tick
        self.slack = slack
        self._spent = 0.0
        self._mark = time.monotonic()
        self._starved = starved
        self._last_starved = starved() if starved is not None else 0.0

    def _catch_up(self) -> None:
        now = time.monotonic()
        gap = min(now - self._mark, self.tick + self.slack)
        if self._starved is not None:
            # the workers waited for a CPU meanwhile (a loaded machine): that is not a hang
            starved = self._starved()
            gap = max(0.0, gap - (starved - self._last_starved))
            self._last_starved = starved
        self._spent += gap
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


class RunQueueWait:
    """Seconds that the slowest of some processes has waited for a CPU since this was made:
    runnable but not running, as Linux's ``/proc/PID/schedstat`` counts it. Summed look after
    look, the worst process each time. A process that is gone, or a system without the file,
    counts no wait."""

    def __init__(self, pids: list[int]):
        self._last = {pid: _runqueue_seconds(pid) for pid in pids}
        self._total = 0.0

    def __call__(self) -> float:
        worst = 0.0
        for pid, before in self._last.items():
            now = _runqueue_seconds(pid)
            if now is None or before is None:
                continue
            worst = max(worst, now - before)
            self._last[pid] = now
        self._total += worst
        return self._total


def _runqueue_seconds(pid: int) -> float | None:
    try:
        with open(f"/proc/{pid}/schedstat") as f:
            return int(f.read().split()[1]) / 1e9
    except (OSError, IndexError, ValueError):
        return None
