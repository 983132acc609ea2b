"""Campaigns on a Ray cluster: every run a Ray actor that runs the whole search where Ray
places it, resumed elsewhere from its last checkpoint when its node is lost.

``taxons campaign FILE --backend ray [--address ADDR]`` (or ``backend = "ray"`` in the file)
runs here instead of :func:`taxons.run.campaign.run_campaign`. Each run gets one actor asking for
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
import signal
import socket
import threading
import time
import traceback
import uuid
from collections import deque
from collections.abc import Callable
from pathlib import Path

from taxons.run.campaign import Campaign, CampaignRun, generations_done, resumes
from taxons.run.ray_pool import require_ray

__all__ = ["SharedStoreError", "check_shared_store", "run_campaign_on_ray"]

#: seconds between two progress lines while runs go on
PROGRESS_EVERY = 30.0
#: lines of a failed run's log shown when it is given up
LOG_TAIL = 8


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
        """Runs (or resumes) the run ``spec`` describes; returns how it ended."""
        import torch

        torch.set_num_threads(spec["threads"])
        log = Path(spec["log"])
        with open(log, "a", buffering=1) as out:
            try:
                return self._run(spec, out)
            except Exception as exc:  # reported to the driver, which decides on a retry
                out.write(traceback.format_exc())
                return {"status": "failed", "message": f"{type(exc).__name__}: {exc}"}

    def _run(self, spec: dict, out) -> dict:
        from taxons.core.job import JobError, load_job
        from taxons.io.recording import Recorder
        from taxons.run.pool import EvaluatorPool
        from taxons.run.session import RunComplete, RunError, resume_run, start_run, validate

        store = Path(spec["store"])
        host = f"{socket.gethostname()} (pid {os.getpid()})"
        try:
            if resumes(store):
                run = resume_run(store, generations=spec["generations"], workers=spec["workers"])
            else:
                job = load_job(spec["job_file"]).with_overrides(
                    method=spec["method"], seed=spec["seed"], generations=spec["generations"]
                )
                environment = validate(job, spec["job_file"], workers=spec["workers"])
                run = start_run(job, environment, store)
        except RunComplete:
            return {"status": "done", "generation": generations_done(store)}
        except (RunError, JobError) as exc:
            message = getattr(exc, "message", str(exc))
            out.write(f"taxons: error: {message}\n")
            return {"status": "failed", "message": message}
        out.write(
            f"{time.strftime('%Y-%m-%d %H:%M:%S')}: {spec['label']} on {host}, from generation "
            f"{run.started_at} to {run.job.generations}\n"
        )

        def progress(report) -> None:
            recorder.log_run(run, report)
            if (report.generation + 1) % 10 == 0:
                out.write(
                    f"generation {report.generation + 1}: archive {report.archive_size}, "
                    f"coverage {report.coverage:.2f}%\n"
                )

        job = run.job
        try:
            with (
                run,
                EvaluatorPool(
                    environment=job.environment.name,
                    options=job.environment.options,
                    workers=spec["workers"],
                ) as pool,
            ):
                # the run's recording, as a local campaign's run writes it
                recorder = Recorder.for_run(run)
                finished = run.execute(pool, on_generation=progress, should_stop=self._stop.is_set)
                recorder.close()
        except RunError as exc:
            out.write(f"taxons: error: {exc.message}\n")
            return {"status": "failed", "message": exc.message}
        generation = run.state.generation
        out.write(f"{'done' if finished else 'stopped'} at generation {generation} on {host}\n")
        return {"status": "done" if finished else "stopped", "generation": generation}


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


def _spec(campaign: Campaign, run: CampaignRun) -> dict:
    logs = (campaign.store / "logs").resolve()
    return {
        "job_file": str(run.job_file),
        "method": run.method,
        "seed": run.seed,
        "generations": run.generations,
        "store": str(run.store.resolve()),
        "workers": campaign.workers_per_run,
        "threads": campaign.threads(),
        "label": run.label,
        "log": str(logs / f"{run.job_name}-{run.method}-seed-{run.seed}.log"),
    }


def _tail(path: str, lines: int = LOG_TAIL) -> str:
    try:
        text = Path(path).read_text(errors="replace").splitlines()
    except OSError:
        return "(no log)"
    return "\n".join(f"    {line}" for line in text[-lines:]) or "    (empty log)"


def run_campaign_on_ray(
    campaign: Campaign, *, echo: Callable[[str], None] = print
) -> tuple[list[CampaignRun], list[tuple[CampaignRun, str]], int | None]:
    """Runs every unfinished run of ``campaign`` as Ray actors.

    Returns:
        (finished, failed, signal): the runs done (now or before); the runs given up, each
        with its last failure and log lines; the signal that stopped the campaign (None
        when it was not stopped).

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


def _run(ray, campaign: Campaign, echo):
    (campaign.store / "logs").mkdir(parents=True, exist_ok=True)
    nodes = check_shared_store(ray, campaign.store)
    todo, finished = [], []
    for run in campaign.runs:
        done = generations_done(run.store)
        (finished if done is not None and done >= run.generations else todo).append(run)
    threads = str(campaign.threads())
    actor_class = ray.remote(max_concurrency=2, max_restarts=0)(RunActor)
    echo(
        f"campaign {campaign.name!r} on Ray ({nodes} nodes, "
        f"{int(ray.cluster_resources().get('CPU', 0))} CPUs): {len(campaign.runs)} runs, "
        f"{len(finished)} finished, {len(todo)} to run, {campaign.workers_per_run} CPUs and "
        f"{threads} torch threads each, into {campaign.store}"
    )
    queue = deque(todo)
    active: dict = {}  # result ref -> (run, actor, start)
    failures: dict[CampaignRun, int] = {}
    failed: list[tuple[CampaignRun, str]] = []
    stopped: list[int] = []

    def handle(signum, _frame):
        if stopped:  # a second signal: at once
            for _, actor, _ in active.values():
                ray.kill(actor)
            os._exit(128 + signum)
        stopped.append(signum)
        echo(f"{signal.Signals(signum).name}: stopping every run after its generation")
        for _, actor, _ in active.values():
            actor.stop.remote()

    previous = {s: signal.signal(s, handle) for s in (signal.SIGINT, signal.SIGTERM)}
    last_line = time.monotonic()
    try:
        while (queue and not stopped) or active:
            # the runs the live nodes hold at once, counted here rather than from Ray's
            # available resources, which lag behind the actors just asked for
            slots = int(ray.cluster_resources().get("CPU", 0)) // campaign.workers_per_run
            free = slots - len(active)
            while queue and not stopped and free > 0:
                run = queue.popleft()
                options = {
                    "num_cpus": campaign.workers_per_run,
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
                actor = actor_class.options(**options).remote()
                active[actor.run.remote(_spec(campaign, run))] = (run, actor, time.monotonic())
                free -= 1
            if not active:
                time.sleep(0.5)  # every run queued waits for a CPU to free up
                continue
            ready, _ = ray.wait(list(active), num_returns=1, timeout=1.0)
            for ref in ready:
                run, actor, start = active.pop(ref)
                try:
                    result = ray.get(ref)
                except ray.exceptions.RayError as exc:  # the actor or its node died
                    result = {"status": "failed", "message": f"{type(exc).__name__}: lost"}
                ray.kill(actor)
                seconds = time.monotonic() - start
                if result["status"] == "done":
                    finished.append(run)
                    count = f"[{len(finished)}/{len(campaign.runs)}]"
                    echo(f"{count} {run.label}: done in {seconds:.0f} s")
                elif result["status"] == "stopped":
                    echo(f"{run.label}: stopped; it resumes when the campaign is run again")
                else:
                    failures[run] = failures.get(run, 0) + 1
                    log = _spec(campaign, run)["log"]
                    if failures[run] >= campaign.max_failures:
                        failed.append((run, f"{result['message']}\n{_tail(log)}"))
                        echo(f"{run.label}: failed {failures[run]} times; given up")
                    else:
                        echo(
                            f"{run.label}: failed ({result['message']}); resuming it from its "
                            f"checkpoint (attempt {failures[run] + 1} of {campaign.max_failures})"
                        )
                        queue.appendleft(run)
            if time.monotonic() - last_line > PROGRESS_EVERY:
                last_line = time.monotonic()
                echo(
                    f"runs: {len(finished)} done, {len(active)} running, {len(queue)} queued, "
                    f"{len(failed)} failed"
                )
    finally:
        for s, h in previous.items():
            signal.signal(s, h)
    return finished, failed, (stopped[0] if stopped else None)
