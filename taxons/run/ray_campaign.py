"""Campaigns on a Ray cluster: every run a Ray actor that runs the whole search where Ray
places it, resumed elsewhere from its last checkpoint when its node is lost.

``taxons campaign FILE --backend ray [--address ADDR]`` (or ``backend = "ray"`` in the file)
runs here instead of :func:`taxons.run.scheduler.run_campaign`. Each run gets one actor asking for
``num_cpus = workers_per_run`` (and one GPU when its job's device is CUDA), so Ray packs runs
onto nodes. The actor runs the run's session in its own process
(:func:`taxons.run.session.start_run` or :func:`taxons.run.session.resume_run`, then
:meth:`taxons.run.session.Run.execute`), with a local pool of
``workers_per_run`` evaluator processes, training the autoencoder on that node; the driver
only schedules, shows progress and retries.

**Stores.** Every node and the driver must see the campaign's store directory at the same
path: the usual shared file system of a cluster. The driver checks this before anything
runs: it writes a probe file there, has one task on every live node read it and write one
of its own, and reads those back; a node that cannot is named and the campaign refused.

**Faults.** An actor that dies (its node lost, its process killed) fails its run's attempt;
the run is submitted again and resumes from its last checkpoint on whichever node Ray picks,
by ``resume_run``, the code path of ``taxons resume``. The store's lock (an ``flock`` on the
shared file system) keeps two processes from writing one store: a run whose old process
still holds it fails that attempt too. A run that fails ``max_failures`` times is given up,
and the campaign ends naming it with the last lines of its log (``STORE/logs/``).

**Stopping.** SIGINT or SIGTERM asks every running actor to stop after its generation in
flight, and the driver waits for them; run again, the campaign goes on where it stopped. A
second signal kills the actors at once (the stores are safe to kill).

**The same results.** A run's torch threads are pinned (``threads_per_run``, default
``workers_per_run``), evaluation does not depend on the worker count, and the session is the
same as ``taxons start``'s, so a run on Ray gives the same store as a local campaign's run
with the same thread settings.
"""

from __future__ import annotations

import os
import socket
import threading
import traceback
import uuid
from collections.abc import Callable
from pathlib import Path

from taxons.run.campaign import Campaign, CampaignRun
from taxons.run.ray_pool import require_ray
from taxons.run.scheduler import CampaignResult, execute_run, schedule

__all__ = [
    "RayBackend",
    "RunActor",
    "SharedStoreError",
    "check_shared_store",
    "run_campaign_on_ray",
]


class SharedStoreError(RuntimeError):
    """A node of the cluster cannot see the campaign's store directory."""


class RunActor:
    """One run of a campaign, in a Ray actor's process (the actor's body)."""

    def __init__(self) -> None:
        self._stop = threading.Event()

    def where(self) -> dict:
        return {"host": socket.gethostname(), "pid": os.getpid()}

    def stop(self) -> None:
        """Asks the run to stop after its generation in flight."""
        self._stop.set()

    def run(self, spec: dict) -> dict:
        """Runs (or resumes) the run ``spec`` describes (:func:`execute_run`, as a local
        campaign's child does); returns how it ended."""
        with open(spec["log"], "a", buffering=1) as out:
            try:
                return execute_run(spec, out, self._stop.is_set)
            except Exception as exc:  # reported to the driver, which decides on a retry
                out.write(traceback.format_exc())
                return {"status": "failed", "message": f"{type(exc).__name__}: {exc}"}


def _probe_node(directory: str, token: str) -> dict:
    """On one node: reads the driver's probe file and writes one of its own."""
    here = Path(directory)
    seen = (here / f".probe-{token}-driver").exists()
    mine = here / f".probe-{token}-{uuid.uuid4().hex}"
    wrote = True
    try:
        mine.write_text(socket.gethostname())
    except OSError:
        wrote = False
    return {"host": socket.gethostname(), "seen": seen, "file": mine.name if wrote else None}


def check_shared_store(ray, directory: Path) -> int:
    """Checks that every live node of the cluster sees ``directory`` as the driver does.

    Returns:
        The number of nodes checked.

    Raises:
        SharedStoreError: a node cannot read the driver's probe file, or the driver cannot
            read the node's.
    """
    from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

    directory = directory.resolve()
    directory.mkdir(parents=True, exist_ok=True)
    token = uuid.uuid4().hex[:12]
    driver_file = directory / f".probe-{token}-driver"
    driver_file.write_text(socket.gethostname())
    probe = ray.remote(num_cpus=0)(_probe_node)
    nodes = [n for n in ray.nodes() if n.get("Alive")]
    try:
        refs = {
            n["NodeManagerAddress"] + f" ({n['NodeID'][:8]})": probe.options(
                scheduling_strategy=NodeAffinitySchedulingStrategy(n["NodeID"], soft=False)
            ).remote(str(directory), token)
            for n in nodes
        }
        for node, ref in refs.items():
            answer = ray.get(ref, timeout=120)
            seen_back = answer["file"] is not None and (directory / answer["file"]).exists()
            if not (answer["seen"] and seen_back):
                raise SharedStoreError(
                    f"{directory}: node {node} ({answer['host']}) does not see this directory "
                    "as the driver does; every node must mount the campaign's store at the "
                    "same path (a shared file system)"
                )
    finally:
        for path in directory.glob(f".probe-{token}-*"):
            path.unlink(missing_ok=True)
    return len(nodes)


def run_campaign_on_ray(
    campaign: Campaign, *, echo: Callable[[str], None] = print
) -> CampaignResult:
    """Runs every unfinished run of ``campaign`` as Ray actors (:class:`RayBackend` under
    :func:`taxons.run.scheduler.schedule`).

    Raises:
        SharedStoreError: a node cannot see the store directory (nothing has run).
    """
    ray = require_ray()
    owns = not ray.is_initialized()
    if owns:
        ray.init(
            address=campaign.ray_address or None,
            include_dashboard=False,
            log_to_driver=False,
            runtime_env={"env_vars": {"MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}},
        )
    try:
        return _run(ray, campaign, echo)
    finally:
        if owns:
            ray.shutdown()


class RayBackend:
    """Each run a Ray actor asking for ``workers_per_run`` CPUs (and a GPU when its job's
    device is CUDA), as many at once as the live nodes' CPUs hold."""

    def __init__(self, ray, campaign: Campaign, nodes: int):
        self.ray = ray
        self.campaign = campaign
        self.nodes = nodes
        self.actor_class = ray.remote(max_concurrency=2, max_restarts=0)(RunActor)
        self.active: dict = {}  # result ref -> (run, actor)

    def where(self) -> tuple[str, str]:
        cpus = int(self.ray.cluster_resources().get("CPU", 0))
        c = self.campaign
        return (
            f" on Ray ({self.nodes} nodes, {cpus} CPUs)",
            f"{c.workers_per_run} CPUs and {c.threads()} torch threads each",
        )

    def capacity(self) -> int:
        # the runs the live nodes hold at once, counted here rather than from Ray's
        # available resources, which lag behind the actors just asked for
        slots = int(self.ray.cluster_resources().get("CPU", 0)) // self.campaign.workers_per_run
        return slots - len(self.active)

    def launch(self, run: CampaignRun, spec: dict) -> None:
        threads = str(spec["threads"])
        options = {
            "num_cpus": self.campaign.workers_per_run,
            "runtime_env": {
                "env_vars": {
                    "OMP_NUM_THREADS": threads,
                    "MKL_NUM_THREADS": threads,
                    "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"),
                }
            },
        }
        if run.wants_gpu:
            options["num_gpus"] = 1
        actor = self.actor_class.options(**options).remote()
        self.active[actor.run.remote(spec)] = (run, actor)

    def collect(self, timeout: float) -> list[tuple[CampaignRun, dict]]:
        if not self.active:
            return []
        ready, _ = self.ray.wait(list(self.active), num_returns=1, timeout=timeout)
        ended = []
        for ref in ready:
            run, actor = self.active.pop(ref)
            try:
                result = self.ray.get(ref)
            except self.ray.exceptions.RayError as exc:  # the actor or its node died
                result = {"status": "failed", "message": f"{type(exc).__name__}: lost"}
            self.ray.kill(actor)
            ended.append((run, result))
        return ended

    def stop(self, signum: int) -> None:
        for _, actor in self.active.values():
            actor.stop.remote()

    def abort(self, signum: int) -> None:
        for _, actor in self.active.values():
            self.ray.kill(actor)


def _run(ray, campaign: Campaign, echo) -> CampaignResult:
    nodes = check_shared_store(ray, campaign.store)
    return schedule(campaign, RayBackend(ray, campaign, nodes), echo=echo)
