"""The evaluator pool: worker processes that each build one simulator and evaluate chunks.

The main process splits a population into chunks, sends each chunk's parameters to a worker
and puts the outcomes back together in chunk order, so the result is the same whatever the
number of workers.

A worker that dies (a segfault in a simulator, the OOM killer) or does not answer within
``timeout`` seconds is handled by killing the pool's processes, starting fresh ones and running
the unfinished chunks again; :attr:`EvaluatorPool.faults` counts these events. Evaluation is
deterministic, so a rerun chunk gives what the first try would have.

``timeout`` counts evaluation only, not a worker's start-up: the pool starts its workers
eagerly and waits (up to ``startup_timeout``) until every one has built its simulator before
it hands out the first chunk, so a slow start (3.7 s for the ant under load, against 0.25 s
for a generation) cannot pass for a hang. The wait hands out short empty tasks until every
one of the ``workers`` processes has answered one: a worker takes tasks only once its
initializer (the simulator's build) has run.

Both timeouts count only the time this process is awake (:class:`taxons.util.clock.AwakeDeadline`):
a run stopped with Ctrl-Z, or any SIGSTOP, and resumed later finds its workers where it left
them, not killed for a hang.

Workers are started with the ``spawn`` context: simulators, EGL contexts and
thread pools do not survive ``fork``. Each worker builds its environment once, from the
environment's name and options (never a pickled object), in the pool's initializer.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import threading
import time
from concurrent.futures import Future, ProcessPoolExecutor
from concurrent.futures import TimeoutError as FutureTimeout
from concurrent.futures.process import BrokenProcessPool
from typing import Any

import numpy as np

from taxons.envs.environment import Environment, Outcome
from taxons.envs.registry import make_environment
from taxons.util.clock import AwakeDeadline, RunQueueWait

__all__ = ["EvaluatorPool", "InProcessPool", "PoolError", "gather", "split", "worker_environment"]


class PoolError(RuntimeError):
    """The pool failed the same chunks more than ``max_retries`` times in a row."""


_ENV: Environment | None = None


def _die_with_parent(parent: int) -> None:
    """Ends this worker soon after the main process ``parent`` dies, even by SIGKILL: an
    orphan would hold the pipes and the CPU of a run that no longer exists. (Linux's
    PR_SET_PDEATHSIG is tied to the thread that started the worker, which may end long before
    the pool.) The parent's pid comes from the parent, since it may already be gone when this
    runs."""

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(0.5)
        os._exit(1)

    threading.Thread(target=watch, name="taxons-parent-watch", daemon=True).start()


def worker_environment(name: str, options: dict[str, Any]) -> Environment:
    """The environment a worker (a process here or a Ray actor) builds once."""
    # MuJoCo reads MUJOCO_GL when it is first imported; set it before any environment loads.
    os.environ.setdefault("MUJOCO_GL", "egl")
    return make_environment(name, options)


def gather(results: dict[int, tuple[np.ndarray, np.ndarray]]) -> Outcome:
    """One outcome from chunk results (frames, positions) keyed by chunk index, in that
    order."""
    ordered = [results[i] for i in range(len(results))]
    return Outcome(
        frames=np.concatenate([r[0] for r in ordered]),
        positions=np.concatenate([r[1] for r in ordered]),
    )


def _init_worker(parent: int, name: str, options: dict[str, Any]) -> None:
    _die_with_parent(parent)
    # Ctrl-C reaches the whole process group; only the main process decides what to do.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    global _ENV
    _ENV = worker_environment(name, options)


def _report_ready() -> int:
    # held a moment, so that a worker that is up does not take every task while another
    # still builds its simulator
    time.sleep(0.02)
    return os.getpid()


def _evaluate_chunk(params: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    assert _ENV is not None, "worker used before its initializer ran"
    outcome = _ENV.evaluate(params)
    return outcome.frames, outcome.positions


def _kill(executor: ProcessPoolExecutor) -> None:
    """Ends ``executor`` and its processes: a hung worker never returns, so shutdown() alone
    would wait for ever.

    A worker killed while it was sending a result leaves the executor's manager thread
    blocked in the middle of that message, and shutdown() joins that thread: the message's
    end never comes, and no end of file either, since this process holds the pipe's write end
    too. Closing that end once the workers are dead gives the thread its end of file."""
    processes = list((getattr(executor, "_processes", None) or {}).values())
    for process in processes:
        process.kill()
    for process in processes:
        process.join()
    results = getattr(executor, "_result_queue", None)
    writer = getattr(results, "_writer", None)
    if writer is not None:
        writer.close()
    executor.shutdown(wait=True, cancel_futures=True)


def _result(future: Future, deadline: AwakeDeadline) -> Any:
    """``future``'s result, or FutureTimeout once ``deadline`` is spent."""
    while True:
        try:
            return future.result(timeout=deadline.wait_time())
        except FutureTimeout:
            if deadline.expired:
                raise


def split(n: int, chunks: int) -> list[slice]:
    """``chunks`` contiguous slices of range(n) whose sizes differ by at most one."""
    chunks = max(1, min(chunks, n))
    bounds = np.linspace(0, n, chunks + 1).round().astype(int)
    return [slice(int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:], strict=True) if b > a]


class InProcessPool:
    """Evaluates in this process, with one environment: for tests, benchmarks and scripts
    that drive a run (:meth:`taxons.run.session.Run.execute`) without worker processes. Results are
    the same as an :class:`EvaluatorPool`'s, whatever its worker count."""

    def __init__(self, environment: Environment):
        self.environment = environment
        self.faults = 0

    def evaluate(self, params: np.ndarray) -> Outcome:
        return self.environment.evaluate(params)

    def __enter__(self) -> InProcessPool:
        return self

    def __exit__(self, *exc: object) -> None:
        pass


class EvaluatorPool:
    """Evaluates populations on ``workers`` processes.

    Args:
        environment: registered name or ``module:Class`` of the environment.
        options: the environment's options from the job.
        workers: number of worker processes (default: all cores).
        chunks_per_worker: how many chunks each worker gets per population; more than one
            evens out episodes of unequal cost.
        timeout: seconds one population may take before its unfinished chunks are taken as
            hung and run again on fresh workers (None: wait for ever); counted from when
            every worker is ready.
        max_retries: fresh starts allowed for one population before :class:`PoolError`.
        startup_timeout: seconds the workers may take to start and build their simulators.
    """

    def __init__(
        self,
        *,
        environment: str,
        options: dict[str, Any] | None = None,
        workers: int | None = None,
        chunks_per_worker: int = 2,
        timeout: float | None = 600.0,
        max_retries: int = 3,
        startup_timeout: float = 600.0,
    ):
        self.workers = workers or os.cpu_count() or 1
        self.chunks_per_worker = chunks_per_worker
        self.timeout = timeout
        self.max_retries = max_retries
        self.startup_timeout = startup_timeout
        self.faults = 0
        self._initargs = (os.getpid(), environment, dict(options or {}))
        self._executor = self._start()

    def _start(self) -> ProcessPoolExecutor:
        """A new executor whose ``workers`` processes have all built their environment. A
        worker that dies while it builds (killed from outside, say) is started again, up to
        ``max_retries`` times in a row; one whose environment cannot be built dies every time,
        and that is the error."""
        for attempt in range(self.max_retries + 1):
            try:
                return self._start_once()
            except BrokenProcessPool:
                if attempt == self.max_retries:
                    raise PoolError(
                        f"the {self.workers} workers did not start: a worker died while "
                        f"building the environment, {attempt + 1} times in a row"
                    ) from None
        raise AssertionError  # unreachable

    def _start_once(self) -> ProcessPoolExecutor:
        executor = ProcessPoolExecutor(
            max_workers=self.workers,
            mp_context=multiprocessing.get_context("spawn"),
            initializer=_init_worker,
            initargs=self._initargs,
        )
        deadline = AwakeDeadline(self.startup_timeout)
        ready: set[int] = set()
        try:
            # a submit with no idle worker starts a process: the first round starts them all
            while len(ready) < self.workers:
                futures = [executor.submit(_report_ready) for _ in range(self.workers)]
                for future in futures:
                    ready.add(_result(future, deadline))
        except BrokenProcessPool:
            _kill(executor)
            raise
        except FutureTimeout:
            _kill(executor)
            raise PoolError(
                f"the {self.workers} workers did not start within {self.startup_timeout:g} s "
                "(timed out while building the environment)"
            ) from None
        return executor

    def _restart(self) -> None:
        _kill(self._executor)
        self._executor = self._start()

    def worker_pids(self) -> list[int]:
        """Process ids of the live workers (all started, and ready, with the pool)."""
        return [p.pid for p in getattr(self._executor, "_processes", {}).values() if p.is_alive()]

    def evaluate(self, params: np.ndarray) -> Outcome:
        """Outcomes of every row of ``params``, in row order."""
        slices = split(len(params), self.workers * self.chunks_per_worker)
        results: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        for _ in range(self.max_retries + 1):
            pending = [i for i in range(len(slices)) if i not in results]
            futures = {}
            # awake time only: a run stopped (Ctrl-Z) past the timeout has hung nothing, and
            # workers waiting for a CPU on a loaded machine are slow, not hung
            deadline = AwakeDeadline(self.timeout, starved=RunQueueWait(self.worker_pids()))
            try:
                # inside the try: a worker that died while idle (between populations) has
                # already marked the executor broken, and submit itself raises
                for i in pending:
                    futures[i] = self._executor.submit(_evaluate_chunk, params[slices[i]])
                for i, future in futures.items():
                    results[i] = _result(future, deadline)
                break
            except (BrokenProcessPool, FutureTimeout):
                # keep what finished, replace the workers, run the rest again
                for i, future in futures.items():
                    if i not in results and future.done() and not future.exception():
                        results[i] = future.result()
                self.faults += 1
                self._restart()
        else:
            raise PoolError(
                f"evaluation failed {self.max_retries + 1} times in a row "
                f"(workers died or hung past {self.timeout} s)"
            )
        return gather(results)

    def close(self) -> None:
        self._executor.shutdown(wait=True, cancel_futures=True)

    def __enter__(self) -> EvaluatorPool:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
