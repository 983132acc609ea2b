"""The evaluator pool on a Ray cluster: one actor per CPU, each with its own simulator.

:class:`RayEvaluatorPool` does what :class:`taxons.run.pool.EvaluatorPool` does, on every machine
of a Ray cluster instead of this one's processes. The driver (the ``taxons`` process) keeps the
autoencoder and the store; it splits each population into chunks, hands a chunk to each idle
actor and the next chunk to whichever finishes first, and puts the outcomes back together by
chunk index. Evaluation is deterministic and nothing random happens in an actor, so a run gives
the same archive on Ray as on the local pool, whatever the cluster's size.

An actor that dies (its node lost, a simulator's segfault, the OOM killer) is replaced by a new
one and its chunk run again; a population whose chunks do not all come back within ``timeout``
seconds has its busy actors killed and replaced the same way. :attr:`RayEvaluatorPool.faults`
counts these events, as the local pool's does.

Ray is an optional dependency (``pip install 'taxons[ray]'``); this module imports it only when
a pool is made, and :func:`require_ray` says how to install it.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from taxons.envs.environment import Environment, Outcome
from taxons.run.pool import PoolError, gather, split, worker_environment
from taxons.util.clock import AwakeDeadline, RunQueueWait

__all__ = ["RayEvaluatorPool", "RayMissingError", "require_ray"]

INSTALL_HINT = "pip install 'taxons[ray]'"


class RayMissingError(RuntimeError):
    """``--backend ray`` was asked for in an environment without Ray."""


def require_ray():
    """The ``ray`` module, or :class:`RayMissingError` saying how to install it."""
    try:
        import ray
    except ImportError as exc:
        raise RayMissingError(
            f"the ray backend needs Ray, which is not installed here ({exc}); "
            f"install it with: {INSTALL_HINT}"
        ) from None
    return ray


class Evaluator:
    """The actor's body: builds the environment once, then evaluates chunks."""

    def __init__(self, name: str, options: dict[str, Any]):
        self.env: Environment = worker_environment(name, options)

    def evaluate(self, params: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        outcome = self.env.evaluate(params)
        return outcome.frames, outcome.positions

    def pid(self) -> int:
        return os.getpid()


class RayEvaluatorPool:
    """Evaluates populations on Ray actors.

    Args:
        environment: registered name or ``module:Class`` of the environment (importable on
            every node: install taxons, and any environment of your own, on each of them).
        options: the environment's options from the job.
        address: the cluster to join (``"auto"``, ``"HOST:PORT"``, ``"ray://HOST:10001"``);
            ``None`` or ``""`` starts a Ray instance on this machine. When Ray is already
            initialised in this process (a test's ``ray.init(num_cpus=2)``), that one is used
            and left running on :meth:`close`.
        workers: number of actors (default: one per CPU of the cluster).
        chunks_per_worker: chunks per actor and population; more than one evens out episodes
            of unequal cost and nodes of unequal speed.
        timeout: seconds one population may take before the actors still busy with it are
            taken as hung and replaced (None: wait for ever); counted from when every actor
            has built its environment, so a slow start is not taken for a hang.
        max_retries: replacements allowed for one population before :class:`PoolError`.
        startup_timeout: seconds new actors may take to start and build their environments.
    """

    def __init__(
        self,
        *,
        environment: str,
        options: dict[str, Any] | None = None,
        address: str | None = None,
        workers: int | None = None,
        chunks_per_worker: int = 2,
        timeout: float | None = 600.0,
        max_retries: int = 3,
        startup_timeout: float = 600.0,
    ):
        ray = require_ray()
        self._ray = ray
        self._owns_ray = not ray.is_initialized()
        if self._owns_ray:
            ray.init(
                address=address or None,
                include_dashboard=False,
                log_to_driver=False,
                configure_logging=False,
            )
        cpus = max(1, int(ray.cluster_resources().get("CPU", 1)))
        self.workers = workers or cpus
        self.chunks_per_worker = chunks_per_worker
        self.timeout = timeout
        self.max_retries = max_retries
        self.startup_timeout = startup_timeout
        self.faults = 0
        # more actors than CPUs share them: an actor asking for a whole CPU that no node has
        # free would wait for ever, and its chunks with it
        share = min(1.0, cpus / self.workers)
        self._remote = ray.remote(num_cpus=share, max_restarts=0, max_task_retries=0)(Evaluator)
        self._args = (environment, dict(options or {}))
        self._actors = [self._new_actor() for _ in range(self.workers)]
        self._await_ready()

    def _await_ready(self) -> None:
        """Waits until every actor has built its environment (its constructor has run)."""
        ray = self._ray
        try:
            self._pids = ray.get(
                [a.pid.remote() for a in self._actors], timeout=self.startup_timeout
            )
        except (ray.exceptions.GetTimeoutError, ray.exceptions.RayActorError) as exc:
            reason = "timed out" if isinstance(exc, ray.exceptions.GetTimeoutError) else "died"
            raise PoolError(
                f"the {len(self._actors)} Ray actors did not start within "
                f"{self.startup_timeout:g} s (an actor {reason} while building the environment)"
            ) from None

    def _new_actor(self):
        return self._remote.remote(*self._args)

    def _replace(self, slot: int) -> None:
        self._ray.kill(self._actors[slot], no_restart=True)
        self._actors[slot] = self._new_actor()

    def actor_pids(self) -> list[int]:
        """Process ids of the actors (for tests and tools)."""
        return self._ray.get([a.pid.remote() for a in self._actors])

    def evaluate(self, params: np.ndarray) -> Outcome:
        """Outcomes of every row of ``params``, in row order."""
        slices = split(len(params), self.workers * self.chunks_per_worker)
        results: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        failures = 0
        while True:
            failed = self._round(params, slices, results)
            if not failed:
                break
            self.faults += 1
            failures += 1
            if failures > self.max_retries:
                raise PoolError(
                    f"evaluation failed {failures} times in a row "
                    f"(Ray actors died or hung past {self.timeout} s)"
                )
            for slot in sorted(failed):
                self._replace(slot)
            self._await_ready()
        return gather(results)

    def _round(self, params: np.ndarray, slices: list[slice], results: dict) -> set[int]:
        """Runs the chunks not in ``results`` yet, each on the next idle actor; returns the
        slots of the actors that died or were still busy at the deadline (their chunks stay
        to do)."""
        ray = self._ray
        todo = [i for i in range(len(slices)) if i not in results]
        running: dict[Any, tuple[int, int]] = {}  # ref -> (chunk, actor slot)
        failed: set[int] = set()
        # awake time only: a driver stopped (Ctrl-Z) past the timeout has hung nothing, and
        # actors waiting for a CPU here (a loaded machine) are slow, not hung; an actor on
        # another node has no schedstat here and counts wall time
        deadline = AwakeDeadline(self.timeout, starved=RunQueueWait(self._pids))

        def give(slot: int) -> None:
            if todo:
                i = todo.pop(0)
                running[self._actors[slot].evaluate.remote(params[slices[i]])] = (i, slot)

        for slot in range(len(self._actors)):
            give(slot)
        while running:
            ready, _ = ray.wait(list(running), num_returns=1, timeout=deadline.wait_time())
            if not ready:
                if not deadline.expired:
                    continue
                # past the deadline: whatever still runs is taken as hung
                failed.update(slot for _, slot in running.values())
                break
            i, slot = running.pop(ready[0])
            try:
                results[i] = ray.get(ready[0])
            except (ray.exceptions.RayActorError, ray.exceptions.WorkerCrashedError):
                failed.add(slot)  # no more work for it; its chunk waits for the replacement
                continue
            give(slot)
        return failed

    def close(self) -> None:
        for actor in self._actors:
            self._ray.kill(actor, no_restart=True)
        self._actors = []
        if self._owns_ray:
            self._ray.shutdown()

    def __enter__(self) -> RayEvaluatorPool:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
