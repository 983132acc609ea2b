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
    max_failures = 3                 # ray: a run whose actor dies more often is given up

Runs live in ``STORE/<job name>/<method>/seed-<seed>`` with their output in
``STORE/logs/``. Runs are started seed by seed (every method of seed 0, then of seed 1, ...),
so a campaign stopped half way holds the same seeds for every method. Started again, a
campaign skips finished runs and resumes unfinished ones from their checkpoints
(``taxons resume``), so its results do not depend on how often it was interrupted.

Each run is a ``taxons`` child process; with several at once, each gets
``cores // parallel`` threads for torch (``OMP_NUM_THREADS``; ``threads_per_run`` sets it), so
they do not fight over cores. The autoencoder's floating-point sums depend on the thread count,
so a campaign's run is bit-identical to a ``taxons start`` of the same job and seed run with
the same ``OMP_NUM_THREADS``, not necessarily to one run with all cores; on the Ray backend
too, where the same ``threads_per_run`` gives the same stores.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
import tomllib
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

from taxons.core.job import JobError, load_job, unknown_key_hint
from taxons.core.methods import METHODS

__all__ = ["Campaign", "CampaignRun", "generations_done", "load_campaign", "run_campaign"]

_KEYS = {
    "name",
    "jobs",
    "methods",
    "seeds",
    "generations",
    "workers_per_run",
    "parallel",
    "threads_per_run",
    "store",
    "backend",
    "ray_address",
    "max_failures",
}
BACKENDS = ("local", "ray")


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
    unknown = sorted(set(raw) - _KEYS)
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
        raise JobError(f"{src}: {unknown[0]}: unknown key{unknown_key_hint(unknown[0], _KEYS)}")
    name = raw.get("name")
    if not isinstance(name, str) or not name or "/" in name:
        raise JobError(f"{src}: name: expected a non-empty string without '/', got {name!r}")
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
    generations = generations if generations is not None else raw.get("generations")
    if generations is not None and (not isinstance(generations, int) or generations < 1):
        raise JobError(f"{src}: generations: expected a positive integer, got {generations!r}")
    workers = raw.get("workers_per_run", 1)
    if not isinstance(workers, int) or workers < 1:
        raise JobError(f"{src}: workers_per_run: expected a positive integer, got {workers!r}")
    cores = os.cpu_count() or 1
    parallel = raw.get("parallel", 0)
    if not isinstance(parallel, int) or parallel < 0:
        raise JobError(f"{src}: parallel: expected 0 or a positive integer, got {parallel!r}")
    parallel = parallel or max(1, cores // workers)
    threads = raw.get("threads_per_run", 0)
    if not isinstance(threads, int) or isinstance(threads, bool) or threads < 0:
        raise JobError(f"{src}: threads_per_run: expected 0 or a positive integer, got {threads!r}")
    backend = backend if backend is not None else raw.get("backend", "local")
    if backend not in BACKENDS:
        raise JobError(f"{src}: backend: expected one of {', '.join(BACKENDS)}, got {backend!r}")
    ray_address = address if address is not None else raw.get("ray_address", "")
    if not isinstance(ray_address, str):
        raise JobError(f"{src}: ray_address: expected a string, got {ray_address!r}")
    if ray_address and backend != "ray":
        raise JobError(f"{src}: ray_address: a Ray cluster's address, only with backend 'ray'")
    max_failures = raw.get("max_failures", 3)
    if not isinstance(max_failures, int) or isinstance(max_failures, bool) or max_failures < 1:
        raise JobError(f"{src}: max_failures: expected a positive integer, got {max_failures!r}")
    store = Path(raw.get("store", Path("store") / name))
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
        threads_per_run=threads,
        backend=backend,
        ray_address=ray_address,
        max_failures=max_failures,
    )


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


def _command(run: CampaignRun, workers: int) -> list[str]:
    # -P: the working directory is not put on the path, so a job's module:Class cannot pick
    # up a file that happens to lie there (the taxons console script behaves the same)
    taxons = [sys.executable, "-P", "-m", "taxons.cli"]
    # not --quiet: without a terminal the run writes plain progress lines into its log
    common = ["--workers", str(workers)]
    if run.resumes:
        return [*taxons, "resume", str(run.store), "--generations", str(run.generations), *common]
    return [
        *taxons,
        "start",
        str(run.job_file),
        "--store",
        str(run.store),
        "--method",
        run.method,
        "--seed",
        str(run.seed),
        "--generations",
        str(run.generations),
        *common,
    ]


def run_campaign(
    campaign: Campaign, *, echo: Callable[[str], None] = print
) -> tuple[list[CampaignRun], list[CampaignRun], int | None]:
    """Runs every unfinished run of ``campaign``.

    Returns:
        (finished, failed, signal): the runs done (now or before), the runs that failed, and
        the signal that stopped the campaign (None when it was not stopped).
    """
    logs = campaign.store / "logs"
    logs.mkdir(parents=True, exist_ok=True)
    todo, finished = [], []
    for run in campaign.runs:
        done = generations_done(run.store)
        if done is not None and done >= run.generations:
            finished.append(run)
        else:
            todo.append(run)
    echo(
        f"campaign {campaign.name!r}: {len(campaign.runs)} runs, {len(finished)} finished, "
        f"{len(todo)} to run, {campaign.parallel} at once, into {campaign.store}"
    )
    threads = str(campaign.threads())
    env = {
        **os.environ,
        "OMP_NUM_THREADS": threads,
        "MKL_NUM_THREADS": threads,
        PARENT_ENV: str(os.getpid()),
    }
    lock = threading.Lock()
    children: set[subprocess.Popen] = set()
    stopped: list[int] = []
    failed: list[CampaignRun] = []

    def handle(signum, _frame):
        stopped.append(signum)
        with lock:
            for child in children:
                child.send_signal(signum)  # each stops after its generation in flight

    previous = {s: signal.signal(s, handle) for s in (signal.SIGINT, signal.SIGTERM)}

    def execute(run: CampaignRun) -> None:
        _wait_for_store(run, stopped, echo)
        if stopped:
            return
        done = generations_done(run.store)
        if done is not None and done >= run.generations:  # the earlier driver's run finished
            with lock:
                finished.append(run)
                echo(f"[{len(finished)}/{len(campaign.runs)}] {run.label}: done")
            return
        log = logs / f"{run.job_name}-{run.method}-seed-{run.seed}.log"
        start = time.perf_counter()
        with open(log, "a") as out:
            with lock:
                # children ignore the terminal's Ctrl-C: the handler above forwards it once
                child = subprocess.Popen(
                    _command(run, campaign.workers_per_run),
                    stdout=out,
                    stderr=subprocess.STDOUT,
                    env=env,
                    start_new_session=True,
                )
                children.add(child)
            code = child.wait()
            with lock:
                children.discard(child)
        seconds = time.perf_counter() - start
        with lock:
            if code == 0:
                finished.append(run)
                echo(f"[{len(finished)}/{len(campaign.runs)}] {run.label}: done in {seconds:.0f} s")
            elif stopped:
                echo(f"{run.label}: stopped; it resumes when the campaign is run again")
            else:
                failed.append(run)
                echo(f"{run.label}: failed (exit {code}); see {log}")

    try:
        with ThreadPoolExecutor(max_workers=campaign.parallel) as pool:
            list(pool.map(execute, todo))
    finally:
        for s, h in previous.items():
            signal.signal(s, h)
    return finished, failed, (stopped[0] if stopped else None)
