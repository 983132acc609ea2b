"""Environments that misbehave once, for the pool's fault tests (imported by the workers).

Each takes the maze's options plus ``marker``: a file path. The first worker that finds the
file deletes it and misbehaves; every evaluation after that is the plain maze's.
"""

import os
import signal
import time

from taxons.envs.maze import HardMaze


def _claim(marker: str) -> bool:
    try:
        os.unlink(marker)
        return True
    except FileNotFoundError:
        return False


class _Once(HardMaze):
    """The maze, whose first evaluation in the worker that claims ``marker`` calls
    :meth:`misbehave` first."""

    def __init__(self, *, marker: str = "", **options):
        super().__init__(**options)
        self.marker = marker

    def misbehave(self) -> None:
        raise NotImplementedError

    def evaluate(self, params):
        if self.marker and _claim(self.marker):
            self.misbehave()
        return super().evaluate(params)


class KillOnce(_Once):
    """Its worker dies (SIGKILL) in the middle of one evaluation."""

    def misbehave(self):
        os.kill(os.getpid(), signal.SIGKILL)


class HangOnce(_Once):
    """Its worker hangs in one evaluation."""

    def misbehave(self):
        time.sleep(3600)


class SlowStart(HardMaze):
    """Takes ``start_delay`` seconds to build in any process but ``main_pid`` (the test's):
    a worker whose simulator is slow to start."""

    def __init__(self, *, start_delay: float = 0.0, main_pid: int = 0, **options):
        super().__init__(**options)
        if os.getpid() != main_pid:
            time.sleep(start_delay)


class TornResultOnce(_Once):
    """Its worker dies in the middle of sending a result: it writes the start of a message on
    the pool's result pipe, a header that promises more bytes than follow, then SIGKILLs
    itself, as a worker killed while its result is in flight would."""

    def misbehave(self):
        import gc
        import multiprocessing.queues
        import struct

        (results,) = [
            o for o in gc.get_objects() if isinstance(o, multiprocessing.queues.SimpleQueue)
        ]
        os.write(results._writer.fileno(), struct.pack("!i", 1 << 20) + b"x" * 100)
        os.kill(os.getpid(), signal.SIGKILL)


class SlowEvaluate(HardMaze):
    """Takes ``delay`` seconds more for every chunk it evaluates."""

    def __init__(self, *, delay: float = 0.0, **options):
        super().__init__(**options)
        self.delay = delay

    def evaluate(self, params):
        time.sleep(self.delay)
        return super().evaluate(params)


class DieAtStart(HardMaze):
    """Its worker dies (SIGKILL) while building the environment: once, in the worker that
    claims ``marker``, or in every worker but ``main_pid`` (the test's) without one."""

    def __init__(self, *, marker: str = "", main_pid: int = 0, **options):
        super().__init__(**options)
        if os.getpid() != main_pid and (not marker or _claim(marker)):
            os.kill(os.getpid(), signal.SIGKILL)
