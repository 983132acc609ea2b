"""Campaigns: every method x seed x job of a comparison, one store each, run as many at once
as the cores allow, resumable.

A campaign file (TOML):

.. code-block:: toml

    name = "paper-maze"
    jobs = ["../maze.toml"]          # job files, relative to this file
    methods = ["taxons", "ns"]       # default: all eight
    seeds = 20                       # seeds 0..19, or a list such as [0, 3, 7]
    generations = 1000               # optional: overrides the jobs' budget
    workers_per_run = 1              # evaluator processes of each run
    parallel = 0                     # runs at once; 0: cores // workers_per_run (local only)
    threads_per_run = 0              # torch threads of each run; 0: cores // parallel
                                     # (local), workers_per_run (ray)
    store = "store/paper-maze"       # optional; default store/<name>, relative to the cwd
    backend = "local"                # or "ray": each run a Ray actor (taxons.run.ray_campaign)
    ray_address = ""                 # with "ray": the cluster; empty starts Ray here
    max_failures = 3                 # a run that fails more often is given up

Runs live in ``STORE/<job name>/<method>/seed-<seed>`` with their output in
``STORE/logs/``. Runs are started seed by seed (every method of seed 0, then of seed 1, ...),
so a campaign stopped half way holds the same seeds for every method. Started again, a
campaign skips finished runs and resumes unfinished ones from their checkpoints
(``taxons resume``), so its results do not depend on how often it was interrupted.

One scheduler (:func:`schedule`) runs every campaign over a :class:`Backend`: local child
processes (:class:`LocalBackend`) or Ray actors (:mod:`taxons.run.ray_campaign`). Both run the
same body, :func:`execute_run`: the run started or resumed and its session driven by
:func:`taxons.run.session.run_session`, as ``taxons start`` and ``resume`` do. A run that fails
is resumed from its checkpoint, up to ``max_failures`` attempts. Locally, with several runs at
once, each gets ``cores // parallel`` threads for torch (``threads_per_run`` sets it), so they
do not fight over cores. The autoencoder's floating-point sums depend on the thread count,
so a campaign's run is bit-identical to a ``taxons start`` of the same job and seed run with
the same ``OMP_NUM_THREADS``, not necessarily to one run with all cores; on the Ray backend
too, where the same ``threads_per_run`` gives the same stores.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
import tomllib
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from queue import Empty, Queue
from typing import Protocol, TextIO

from taxons.core.config import BackendName, check_options, field_types, option
from taxons.core.job import JobError, coerce_value, load_job, unknown_key_hint
from taxons.core.methods import METHODS

__all__ = [
    "Backend",
    "Campaign",
    "CampaignFile",
    "CampaignResult",
    "CampaignRun",
    "LocalBackend",
    "check_campaign",
    "execute_run",
    "generations_done",
    "load_campaign",
    "run_campaign",
    "run_spec",
    "schedule",
]


@dataclass(frozen=True)
class CampaignFile:
    """A campaign file's keys beside ``jobs``, ``methods`` and ``seeds`` (lists, checked in
    :func:`load_campaign`): their types, bounds and help, validated from the fields as a
    job's are (:mod:`taxons.core.config`)."""

    name: str = option(
        "",
        "names the campaign's store (store/<name>)",
        pattern=r"[^/]+",
        message="expected a non-empty string without '/'",
    )
    generations: int = option(0, "overrides the jobs' budget (0: each job's own)", min=0)
    workers_per_run: int = option(1, "evaluator processes of each run", min=1)
    parallel: int = option(0, "runs at once; 0: cores // workers_per_run (local)", min=0)
    threads_per_run: int = option(
        0, "torch threads of each run; 0: cores // parallel (local), workers_per_run (Ray)", min=0
    )
    store: str = option("", "where the stores go; empty: store/<name>, from the working directory")
    backend: BackendName = option("local", "local child processes, or Ray actors")
    ray_address: str = option("", "with backend ray: the cluster; empty starts Ray here")
    max_failures: int = option(3, "attempts of a failing run before it is given up", min=1)


@dataclass(frozen=True)
class CampaignRun:
    """One store of a campaign."""

    job_file: Path
    job_name: str
    method: str
    seed: int
    generations: int
    store: Path
    #: the job's ``autoencoder.device``, read once with the job, for the Ray scheduler
    device: str = "auto"

    @property
    def label(self) -> str:
        return f"{self.job_name} {self.method} seed {self.seed}"

    @property
    def resumes(self) -> bool:
        return resumes(self.store)

    @property
    def wants_gpu(self) -> bool:
        return self.device.startswith("cuda")


@dataclass(frozen=True)
class Campaign:
    name: str
    source: Path
    runs: tuple[CampaignRun, ...]
    store: Path
    workers_per_run: int
    parallel: int
    threads_per_run: int = 0
    backend: str = "local"
    ray_address: str = ""
    max_failures: int = 3

    def threads(self, cores: int | None = None) -> int:
        """Torch threads of each run: ``threads_per_run``, else ``cores // parallel`` on
        this machine (local) or ``workers_per_run`` (ray, where a run has that many CPUs)."""
        if self.threads_per_run:
            return self.threads_per_run
        if self.backend == "ray":
            return self.workers_per_run
        return max(1, (cores or os.cpu_count() or 1) // self.parallel)


def load_campaign(
    path: str | Path,
    *,
    generations: int | None = None,
    seeds: int | None = None,
    backend: str | None = None,
    address: str | None = None,
    only_jobs: Sequence[str] = (),
    only_methods: Sequence[str] = (),
    only_seeds: Sequence[int] = (),
) -> Campaign:
    """Reads and checks a campaign file, and every job file it names.

    ``generations`` and ``seeds`` (a count: seeds 0 to seeds - 1) override the file's: a
    campaign run first at a smaller budget, then again at the file's, extends the same stores
    (``taxons resume --generations``), which gives the same runs as the full budget at once.
    ``backend`` and ``address`` override the file's ``backend`` and ``ray_address``.

    ``only_jobs`` (job names), ``only_methods`` and ``only_seeds`` keep the plan's runs of
    those jobs, methods and seeds, in the plan's order, for running a part of a campaign
    first (the cheap environment's seeds before the costly one's), or only the seeds a fresh
    checkout lacks when the others' results are already kept as run digests. The runs and
    their stores are the ones the whole campaign has, so running the rest later without the
    filter skips what is done. A name the campaign does not hold is an error, not an empty
    plan.

    Raises:
        JobError: the file is missing or malformed, or one of its jobs is (the message names
            the key or the job file).
    """
    path = Path(path)
    src = str(path)
    try:
        raw = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise JobError(f"{src}: no such campaign file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise JobError(f"{src}: cannot read the campaign file: {exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise JobError(f"{src}: not valid TOML: {exc}") from None
    scalar_keys = {f.name for f in fields(CampaignFile)}
    keys = scalar_keys | {"jobs", "methods", "seeds"}
    unknown = sorted(set(raw) - keys)
    if (
        unknown
        and "jobs" not in raw
        and {"method", "search", "autoencoder", "environment"} & set(raw)
    ):
        raise JobError(
            f"{src}: this is a job file, not a campaign file (it has no 'jobs' list); run it "
            f"with 'taxons start {src}', or name it in a campaign's jobs = [...]"
        )
    if unknown:
        raise JobError(f"{src}: {unknown[0]}: unknown key{unknown_key_hint(unknown[0], keys)}")
    if "name" not in raw:
        raise JobError(f"{src}: name: missing (it names the campaign's store)")
    jobs = raw.get("jobs")
    if not isinstance(jobs, list) or not jobs or not all(isinstance(j, str) for j in jobs):
        raise JobError(f"{src}: jobs: expected a non-empty list of job file paths")
    methods = raw.get("methods", list(METHODS))
    if not isinstance(methods, list) or not methods:
        raise JobError(f"{src}: methods: expected a non-empty list")
    for m in methods:
        if m not in METHODS:
            raise JobError(f"{src}: methods: unknown method {m!r} (known: {', '.join(METHODS)})")
    seeds = seeds if seeds is not None else raw.get("seeds", 20)
    if isinstance(seeds, int) and not isinstance(seeds, bool) and seeds >= 1:
        seeds = list(range(seeds))
    elif not (
        isinstance(seeds, list)
        and seeds
        and all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in seeds)
        and len(set(seeds)) == len(seeds)
    ):
        raise JobError(f"{src}: seeds: expected a positive count or a list of distinct seeds")
    types = field_types(CampaignFile)
    scalars = {
        name: coerce_value(raw[name], types[name], f"{src}: {name}")
        for name in scalar_keys
        if name in raw
    }
    overrides = {"generations": generations, "backend": backend, "ray_address": address}
    scalars.update({k: v for k, v in overrides.items() if v is not None})
    spec = CampaignFile(**scalars)
    problem = check_options(spec, f"{src}: ")
    if problem is not None:
        raise JobError(problem)
    if spec.ray_address and spec.backend != "ray":
        raise JobError(f"{src}: ray_address: a Ray cluster's address, only with backend 'ray'")
    name, generations, workers = spec.name, spec.generations or None, spec.workers_per_run
    parallel = spec.parallel or max(1, (os.cpu_count() or 1) // workers)
    store = Path(spec.store or Path("store") / name)
    runs = []
    loaded = []
    for entry in jobs:
        job_file = (path.parent / entry).resolve()
        job = load_job(job_file)  # a JobError names the job file and key
        loaded.append((job_file, job))
    job_names = [job.name for _, job in loaded]
    parts = (
        ("job", only_jobs, job_names),
        ("method", only_methods, methods),
        ("seed", only_seeds, seeds),
    )
    for what, wanted, held in parts:
        for name_ in wanted:
            if name_ not in held:
                has = ", ".join(map(str, held))
                raise JobError(f"{src}: no {what} {name_!r} in this campaign (it has: {has})")
    if only_jobs:
        loaded = [(f, job) for f, job in loaded if job.name in only_jobs]
    if only_methods:
        methods = [m for m in methods if m in only_methods]
    if only_seeds:
        seeds = [seed for seed in seeds if seed in only_seeds]
    for seed in seeds:
        for job_file, job in loaded:
            for method in methods:
                g = generations or job.generations
                runs.append(
                    CampaignRun(
                        job_file=job_file,
                        job_name=job.name,
                        method=method,
                        seed=seed,
                        generations=g,
                        store=store / job.name / method / f"seed-{seed}",
                        device=job.autoencoder.device,
                    )
                )
    return Campaign(
        name=name,
        source=path,
        runs=tuple(runs),
        store=store,
        workers_per_run=workers,
        parallel=parallel,
        threads_per_run=spec.threads_per_run,
        backend=spec.backend,
        ray_address=spec.ray_address,
        max_failures=spec.max_failures,
    )


def check_campaign(campaign: Campaign) -> None:
    """Checks, before anything runs, that every job of ``campaign`` can build its environment
    here, and that Ray is installed for the Ray backend.

    Raises:
        JobError: a job's environment cannot be built (the message names the job file).
        RayMissingError: the Ray backend without Ray installed.
    """
    from taxons.run.ray_pool import require_ray
    from taxons.run.session import check_environment

    for job_file in dict.fromkeys(r.job_file for r in campaign.runs):
        check_environment(load_job(job_file), str(job_file))
    if campaign.backend == "ray":
        require_ray()


def resumes(store: Path) -> bool:
    """Whether a campaign's run goes on from ``store`` rather than starting it: the one rule
    both backends follow, the local one in its command line and the Ray actor where it runs.
    A store with an archive file is resumed whatever state it is in, because ``resume_run``
    is what sorts out a store stopped before its first checkpoint, a finished one or a
    damaged one."""
    from taxons.io.store import is_store

    return is_store(store)


def generations_done(store: Path) -> int | None:
    """Generations a run's store holds, or None when it has none (or cannot be read as is:
    ``taxons resume`` then sorts it out)."""
    from taxons.io.store import Store, StoreError, is_store

    if not is_store(store):
        return None
    try:
        with Store.open(store) as s:
            return int(s.summary()["generation"])
    except (StoreError, OSError):
        return None


#: set in a campaign's children to the driver's pid: they stop (SIGTERM: after their
#: generation in flight) when the driver dies, however it dies
PARENT_ENV = "TAXONS_CAMPAIGN_DRIVER"


def die_with_parent() -> None:
    """In a campaign's child: asks the kernel for a SIGTERM when the driver dies (Linux's
    ``PR_SET_PDEATHSIG``), and sends it now if the driver is already gone. Elsewhere, or
    outside a campaign, does nothing; a new driver then waits for the run's lock instead."""
    driver = os.environ.get(PARENT_ENV)
    if not driver or not sys.platform.startswith("linux"):
        return
    import ctypes

    pr_set_pdeathsig = 1
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.prctl(pr_set_pdeathsig, signal.SIGTERM, 0, 0, 0) != 0:
            return
    except (OSError, AttributeError):
        return
    if str(os.getppid()) != driver:  # it died before the request took
        os.kill(os.getpid(), signal.SIGTERM)


def _wait_for_store(run: CampaignRun, stopped: list[int], echo: Callable[[str], None]) -> None:
    """Waits while another live process holds the run's store: an earlier driver's child,
    left to finish its generation in flight."""
    from taxons.io.store import StoreError, StoreLock

    said = False
    while not stopped:
        try:
            StoreLock.check_free(run.store)
            return
        except StoreError as exc:
            if not said:
                echo(f"{run.label}: waiting: {str(exc).split('; ')[0]}")
                said = True
        time.sleep(0.5)


# --- one run of a campaign, wherever it executes -------------------------------------------

#: without a terminal, a run's log gets a progress line every generations/PROGRESS_LINES
#: generations and at least every PROGRESS_SECONDS, as ``taxons start`` writes them
PROGRESS_LINES = 20
PROGRESS_SECONDS = 60.0


def run_spec(campaign: Campaign, run: CampaignRun) -> dict:
    """What a backend hands the process that executes ``run`` (JSON-able: a child's argument,
    a Ray actor's call)."""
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


def execute_run(spec: dict, out: TextIO, should_stop: Callable[[], bool]) -> dict:
    """Starts or resumes (:func:`resumes`) the run ``spec`` describes and runs its session
    (:func:`taxons.run.session.run_session`) until its budget or ``should_stop()``, writing
    its progress to ``out``. The body of a campaign's run on every backend.

    Returns:
        ``{"status": "done" | "stopped" | "failed", "generation": N}``, with ``"message"``
        and ``"code"`` (the exit code ``taxons start`` would give) when it failed. A failure
        inside the search propagates.
    """
    import torch

    from taxons.run.session import (
        RunComplete,
        RunError,
        resume_run,
        run_session,
        start_run,
        validate,
    )

    torch.set_num_threads(spec["threads"])
    store = Path(spec["store"])
    host = f"{socket.gethostname()} (pid {os.getpid()})"

    def failed(message: str, code: int) -> dict:
        out.write(f"taxons: error: {message}\n")
        return {"status": "failed", "message": message, "code": code}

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
    except RunError as exc:
        return failed(exc.message, exc.code)
    except JobError as exc:
        return failed(str(exc), 2)
    total = run.job.generations
    out.write(
        f"{time.strftime('%Y-%m-%d %H:%M:%S')}: {spec['label']} on {host}, from generation "
        f"{run.started_at} to {total}\n"
    )
    out.flush()
    every = max(1, total // PROGRESS_LINES)
    last = time.monotonic()

    def progress(report) -> None:
        nonlocal last
        done, now = report.generation + 1, time.monotonic()
        if done % every == 0 or done == total or now - last >= PROGRESS_SECONDS:
            last = now
            out.write(
                f"generation {done} of {total}: archive {report.archive_size}, "
                f"coverage {report.coverage:.2f}%\n"
            )
            out.flush()

    try:
        end = run_session(
            run, workers=spec["workers"], on_generation=progress, should_stop=should_stop
        )
    except RunError as exc:
        return failed(exc.message, exc.code)
    generation = end.summary["generation"]
    status = "done" if end.finished else "stopped"
    out.write(f"{status} at generation {generation} on {host}\n")
    return {"status": status, "generation": generation}


def child_main() -> None:
    """A local campaign's child process: ``python -c "...child_main()" SPEC_JSON``.

    Exits 0 when the run's budget is done, 128 + the signal when a SIGINT or SIGTERM stopped
    it after its generation in flight, the run's error code (1 or 2) when it failed."""
    from taxons.run.session import StopRequest

    die_with_parent()
    spec = json.loads(sys.argv[1])
    stop = StopRequest()
    stop.install()
    result = execute_run(spec, sys.stderr, stop)
    sys.stderr.flush()
    if result["status"] == "stopped":
        sys.exit(128 + (stop.signal or signal.SIGTERM))
    sys.exit(0 if result["status"] == "done" else result.get("code", 1))


_CHILD = "from taxons.run.campaign import child_main; child_main()"


def child_command(spec: dict) -> list[str]:
    """The command line of a local campaign's child for the run ``spec``."""
    # -P: the working directory is not put on the path, so a job's module:Class cannot pick
    # up a file that happens to lie there (the taxons console script behaves the same)
    return [sys.executable, "-P", "-c", _CHILD, json.dumps(spec)]


# --- the scheduler, over a backend ---------------------------------------------------------

#: seconds between two progress lines while runs go on
PROGRESS_EVERY = 30.0
#: lines of a failed run's log shown when it is given up
LOG_TAIL = 8


@dataclass(frozen=True)
class CampaignResult:
    """How a campaign's runs ended, whatever the backend.

    Attributes:
        finished: the runs done (now or before).
        failed: the runs given up, each with its last failure and the last lines of its log.
        stopped: the signal that stopped the campaign, or None.
    """

    finished: list[CampaignRun]
    failed: list[tuple[CampaignRun, str]]
    stopped: int | None


class Backend(Protocol):
    """Where a campaign's runs execute. The scheduler (:func:`schedule`) decides what runs
    when, retries and stops; a backend only starts runs and says how they ended, each with
    the result :func:`execute_run` returns."""

    def where(self) -> tuple[str, str]:
        """Words for the campaign's first line: where (``" on Ray (3 nodes, 24 CPUs)"``)
        and how each run is given resources (``"2 at once"``)."""

    def capacity(self) -> int:
        """How many more runs it can take now."""

    def launch(self, run: CampaignRun, spec: dict) -> None:
        """Starts ``run`` (``spec``: :func:`run_spec`) and returns at once."""

    def collect(self, timeout: float) -> list[tuple[CampaignRun, dict]]:
        """The runs that ended since the last call, waiting up to ``timeout`` for one."""

    def stop(self, signum: int) -> None:
        """Asks every running run to stop after its generation in flight."""

    def abort(self, signum: int) -> None:
        """Ends every running run at once (the stores are safe to kill)."""


def _tail(path: str, lines: int = LOG_TAIL) -> str:
    try:
        text = Path(path).read_text(errors="replace").splitlines()
    except OSError:
        return "(no log)"
    return "\n".join(f"    {line}" for line in text[-lines:]) or "    (empty log)"


def schedule(
    campaign: Campaign, backend: Backend, *, echo: Callable[[str], None] = print
) -> CampaignResult:
    """Runs every unfinished run of ``campaign`` on ``backend``: as many at once as it takes,
    in the plan's order; a failed run is resumed from its checkpoint up to ``max_failures``
    times, then given up. SIGINT or SIGTERM stop every run after its generation in flight; a
    second signal ends them and this process at once (exit 128 + the signal)."""
    (campaign.store / "logs").mkdir(parents=True, exist_ok=True)
    queue, finished = deque(), []
    for run in campaign.runs:
        done = generations_done(run.store)
        (finished if done is not None and done >= run.generations else queue).append(run)
    where, how = backend.where()
    echo(
        f"campaign {campaign.name!r}{where}: {len(campaign.runs)} runs, {len(finished)} "
        f"finished, {len(queue)} to run, {how}, into {campaign.store}"
    )
    active: dict[CampaignRun, float] = {}  # run -> its start
    failures: dict[CampaignRun, int] = {}
    failed: list[tuple[CampaignRun, str]] = []
    stopped: list[int] = []

    def handle(signum, _frame):
        if stopped:  # a second signal: at once
            backend.abort(signum)
            os._exit(128 + signum)
        stopped.append(signum)
        echo(f"{signal.Signals(signum).name}: stopping every run after its generation")
        backend.stop(signum)

    previous = {s: signal.signal(s, handle) for s in (signal.SIGINT, signal.SIGTERM)}
    last_line = time.monotonic()
    try:
        while (queue and not stopped) or active:
            free = backend.capacity()
            while queue and not stopped and free > 0:
                run = queue.popleft()
                backend.launch(run, run_spec(campaign, run))
                active[run] = time.monotonic()
                free -= 1
            if not active:
                time.sleep(0.5)  # every run queued waits for room
                continue
            for run, result in backend.collect(timeout=1.0):
                seconds = time.monotonic() - active.pop(run)
                if result["status"] == "done":
                    finished.append(run)
                    count = f"[{len(finished)}/{len(campaign.runs)}]"
                    echo(f"{count} {run.label}: done in {seconds:.0f} s")
                elif result["status"] == "stopped" or stopped:
                    echo(f"{run.label}: stopped; it resumes when the campaign is run again")
                else:
                    failures[run] = failures.get(run, 0) + 1
                    log = run_spec(campaign, run)["log"]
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
                given_up = f", {len(failed)} given up" if failed else ""
                echo(
                    f"runs: {len(finished)} done, {len(active)} running, {len(queue)} queued"
                    f"{given_up}"
                )
    finally:
        for s, h in previous.items():
            signal.signal(s, h)
    return CampaignResult(finished=finished, failed=failed, stopped=stopped[0] if stopped else None)


class LocalBackend:
    """Each run a child process of this machine (:func:`child_main`), ``parallel`` at once,
    their torch threads pinned with ``OMP_NUM_THREADS``; a child whose store an earlier
    driver's child still holds waits for it first."""

    def __init__(self, campaign: Campaign, *, echo: Callable[[str], None] = print):
        self.campaign = campaign
        self.echo = echo
        threads = str(campaign.threads())
        self.env = {
            **os.environ,
            "OMP_NUM_THREADS": threads,
            "MKL_NUM_THREADS": threads,
            PARENT_ENV: str(os.getpid()),
        }
        self.lock = threading.Lock()
        self.children: set[subprocess.Popen] = set()
        self.stopping: list[int] = []
        self.running = 0
        self.ended: Queue[tuple[CampaignRun, dict]] = Queue()

    def where(self) -> tuple[str, str]:
        return "", f"{self.campaign.parallel} at once"

    def capacity(self) -> int:
        return self.campaign.parallel - self.running

    def launch(self, run: CampaignRun, spec: dict) -> None:
        self.running += 1
        threading.Thread(target=self._execute, args=(run, spec), daemon=True).start()

    def _execute(self, run: CampaignRun, spec: dict) -> None:
        try:
            result = self._child(run, spec)
        except Exception as exc:  # the thread must always report its run
            result = {"status": "failed", "message": f"{type(exc).__name__}: {exc}"}
        self.ended.put((run, result))

    def _child(self, run: CampaignRun, spec: dict) -> dict:
        _wait_for_store(run, self.stopping, self.echo)
        if self.stopping:
            return {"status": "stopped"}
        with open(spec["log"], "a") as out:
            with self.lock:
                # children ignore the terminal's Ctrl-C: stop() forwards it once
                child = subprocess.Popen(
                    child_command(spec),
                    stdout=out,
                    stderr=subprocess.STDOUT,
                    env=self.env,
                    start_new_session=True,
                )
                self.children.add(child)
            code = child.wait()
            with self.lock:
                self.children.discard(child)
        if code == 0:
            return {"status": "done"}
        if self.stopping:
            return {"status": "stopped"}
        return {"status": "failed", "message": f"exit {code}; see {spec['log']}"}

    def collect(self, timeout: float) -> list[tuple[CampaignRun, dict]]:
        ended = []
        try:
            ended.append(self.ended.get(timeout=timeout))
            while True:
                ended.append(self.ended.get_nowait())
        except Empty:
            pass
        self.running -= len(ended)
        return ended

    def _signal_children(self, signum: int) -> None:
        with self.lock:
            for child in self.children:
                child.send_signal(signum)

    def stop(self, signum: int) -> None:
        self.stopping.append(signum)
        self._signal_children(signum)  # each stops after its generation in flight

    def abort(self, signum: int) -> None:
        self._signal_children(signum)  # a second signal: each child stops at once


def run_campaign(campaign: Campaign, *, echo: Callable[[str], None] = print) -> CampaignResult:
    """Runs every unfinished run of ``campaign`` on this machine's processes
    (:class:`LocalBackend`); a campaign on Ray runs through
    :func:`taxons.run.ray_campaign.run_campaign_on_ray`, the same scheduler on Ray actors."""
    return schedule(campaign, LocalBackend(campaign, echo=echo), echo=echo)
