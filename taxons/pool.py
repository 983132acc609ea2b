"""The evaluator pool: worker processes that each build one simulator and evaluate chunks.

The main process splits a population into chunks, sends each chunk's parameters to a worker
and puts the outcomes back together in chunk order, so the result is the same whatever the
number of workers. Workers are started with the ``spawn`` context: simulators, EGL contexts and
thread pools do not survive ``fork``. Each worker builds its environment once, from the
environment's name and options (never a pickled object), in the pool's initializer.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import numpy as np

from taxons.environment import Environment, Outcome, make_environment

__all__ = ["EvaluatorPool", "split"]

_ENV: Environment | None = None


def _init_worker(name: str, options: dict[str, Any]) -> None:
    # Ctrl-C reaches the whole process group; only the main process decides what to do.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # MuJoCo reads MUJOCO_GL when it is first imported; set it before any environment loads.
    os.environ.setdefault("MUJOCO_GL", "egl")
    global _ENV
    _ENV = make_environment(name, options)


def _evaluate_chunk(params: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    assert _ENV is not None, "worker used before its initializer ran"
    outcome = _ENV.evaluate(params)
    return outcome.frames, outcome.positions


def split(n: int, chunks: int) -> list[slice]:
    """``chunks`` contiguous slices of range(n) whose sizes differ by at most one."""
    chunks = max(1, min(chunks, n))
    bounds = np.linspace(0, n, chunks + 1).round().astype(int)
    return [slice(int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:], strict=True) if b > a]


class EvaluatorPool:
    """Evaluates populations on ``workers`` processes.

    Args:
        environment: registered name or ``module:Class`` of the environment.
        options: the environment's options from the job.
        workers: number of worker processes (default: all cores).
        chunks_per_worker: how many chunks each worker gets per population; more than one
            evens out episodes of unequal cost.
    """

    def __init__(
        self,
        *,
        environment: str,
        options: dict[str, Any] | None = None,
        workers: int | None = None,
        chunks_per_worker: int = 2,
    ):
        self.workers = workers or os.cpu_count() or 1
        self.chunks_per_worker = chunks_per_worker
        self._executor = ProcessPoolExecutor(
            max_workers=self.workers,
            mp_context=multiprocessing.get_context("spawn"),
            initializer=_init_worker,
            initargs=(environment, dict(options or {})),
        )

    def evaluate(self, params: np.ndarray) -> Outcome:
        """Outcomes of every row of ``params``, in row order."""
        slices = split(len(params), self.workers * self.chunks_per_worker)
        futures = [self._executor.submit(_evaluate_chunk, params[s]) for s in slices]
        results = [f.result() for f in futures]
        return Outcome(
            frames=np.concatenate([r[0] for r in results]),
            positions=np.concatenate([r[1] for r in results]),
        )

    def close(self) -> None:
        self._executor.shutdown(wait=True, cancel_futures=True)

    def __enter__(self) -> EvaluatorPool:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
