"""Campaigns: every method x seed x job of a comparison, one store each, resumable: the
campaign file and the plan it makes (run by :mod:`taxons.run.scheduler`).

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
(``taxons resume``), so its results do not depend on how often it was interrupted. On a
machine that lacks the stores (a fresh clone, another node), runs kept as run digests
(``kept``: a report's ``runs/``) count as finished where they hold the same job at the whole
budget, so the campaign runs only what the results lack.

Locally, with several runs at once, each gets ``cores // parallel`` threads for torch
(``threads_per_run`` sets it), so they do not fight over cores. The autoencoder's floating-
point sums depend on the thread count, so a campaign's run is bit-identical to a ``taxons
start`` of the same job and seed run with the same ``OMP_NUM_THREADS``, not necessarily to
one run with all cores; on the Ray backend too, where the same ``threads_per_run`` gives the
same stores.
"""

from __future__ import annotations

import os
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import TYPE_CHECKING

from taxons.core.config import (
    MAX_THREADS,
    BackendName,
    SearchConfig,
    check_options,
    field_types,
    option,
)
from taxons.core.job import Job, JobError, coerce_value, load_job, parse_job, unknown_key_hint
from taxons.core.methods import METHODS

if TYPE_CHECKING:  # h5py comes with the digests' module: read only where digests are kept
    from taxons.io.digest import RunResult

__all__ = [
    "Campaign",
    "CampaignFile",
    "CampaignRun",
    "check_campaign",
    "generations_done",
    "load_campaign",
    "resumes",
]


#: the most seeds one campaign plans (the paper's comparison has 20)
MAX_SEEDS = 1000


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
        0,
        "torch threads of each run; 0: cores // parallel (local), workers_per_run (Ray)",
        min=0,
        max=MAX_THREADS,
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
    #: runs done elsewhere, kept as run digests: finished, whether or not their store is here
    kept: frozenset[CampaignRun] = frozenset()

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
    parallel: int | None = None,
    workers_per_run: int | None = None,
    only_jobs: Sequence[str] = (),
    only_methods: Sequence[str] = (),
    only_seeds: Sequence[int] = (),
    kept: Sequence[RunResult] = (),
) -> Campaign:
    """Reads and checks a campaign file, and every job file it names.

    ``generations`` and ``seeds`` (a count: seeds 0 to seeds - 1) override the file's: a
    campaign run first at a smaller budget, then again at the file's, extends the same stores
    (``taxons resume --generations``), which gives the same runs as the full budget at once.
    ``backend`` and ``address`` override the file's ``backend`` and ``ray_address``.
    ``parallel`` overrides how many runs go at once (two campaigns sharing a machine, one
    run each); where ``threads_per_run`` is 0 the runs' torch threads follow it, which
    changes their trainings' sums, so the shipped campaigns pin ``threads_per_run``.
    ``workers_per_run`` overrides each run's evaluator processes (the campaign's last run
    alone on a machine whose other cores are idle); evaluation does not depend on it, and
    where ``parallel`` is 0 the runs at once follow it. Where ``threads_per_run`` is 0 the
    torch threads follow it too (through ``parallel`` here, directly on Ray), so, as with
    ``parallel``, only a campaign that pins ``threads_per_run`` gives the same stores at any
    ``workers_per_run``.

    ``only_jobs`` (job names), ``only_methods`` and ``only_seeds`` keep the plan's runs of
    those jobs, methods and seeds, in the plan's order, for running a part of a campaign
    first (the cheap environment's seeds before the costly one's), or only the seeds a fresh
    checkout lacks when the others' results are already kept as run digests. The runs and
    their stores are the ones the whole campaign has, so running the rest later without the
    filter skips what is done. A name the campaign does not hold is an error, not an empty
    plan.

    ``kept`` (run digests as :func:`taxons.io.digest.load_digests` reads them) marks the
    plan's runs they hold as finished (:attr:`Campaign.kept`): a digest
    stands for a run of the same job name, method and seed when it ran the job the campaign
    would run (its job file with the run's method, seed and budget; environment options left
    at their defaults count as written out) for at least the run's generations. A shorter
    digest stands for nothing, so its run goes on (from its store, or from the start).
    Digests of runs the plan does not hold are left out: a results directory may keep other
    runs.

    Raises:
        JobError: the file is missing or malformed, or one of its jobs is (the message names
            the key or the job file); or a kept digest ran another job than the campaign's
            run of its name (the message names the digest and the first key that differs).
    """
    path = Path(path)
    src = str(path)
    raw = _read_campaign_file(path)
    jobs, methods, seeds = _campaign_lists(raw, src, seeds)
    overrides = {
        "generations": generations,
        "backend": backend,
        "ray_address": address,
        "parallel": parallel,
        "workers_per_run": workers_per_run,
    }
    spec = _campaign_options(raw, src, overrides)
    name, generations, workers = spec.name, spec.generations or None, spec.workers_per_run
    parallel = spec.parallel or max(1, (os.cpu_count() or 1) // workers)
    store = Path(spec.store or Path("store") / name)
    # a JobError names the job file and key
    loaded = [(f, load_job(f)) for f in ((path.parent / entry).resolve() for entry in jobs)]
    parts = (
        ("job", only_jobs, [job.name for _, job in loaded]),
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
    runs = [
        CampaignRun(
            job_file=job_file,
            job_name=job.name,
            method=method,
            seed=seed,
            generations=generations or job.generations,
            store=store / job.name / method / f"seed-{seed}",
            device=job.autoencoder.device,
        )
        for seed in seeds
        for job_file, job in loaded
        for method in methods
    ]
    return Campaign(
        name=name,
        source=path,
        runs=tuple(runs),
        kept=_kept_runs(runs, dict(loaded), kept),
        store=store,
        workers_per_run=workers,
        parallel=parallel,
        threads_per_run=spec.threads_per_run,
        backend=spec.backend,
        ray_address=spec.ray_address,
        max_failures=spec.max_failures,
    )


def _campaign_options(raw: dict, src: str, overrides: dict) -> CampaignFile:
    """The file's scalar keys (:class:`CampaignFile`), each coerced and checked, with the
    command line's ``overrides`` (None: the file's) over them.

    Raises:
        JobError: a key of the wrong type or out of range (the message names it).
    """
    types = field_types(CampaignFile)
    scalars = {
        name: coerce_value(raw[name], types[name], f"{src}: {name}")
        for name in (f.name for f in fields(CampaignFile))
        if name in raw
    }
    scalars.update({k: v for k, v in overrides.items() if v is not None})
    spec = CampaignFile(**scalars)
    problem = check_options(spec, f"{src}: ")
    if problem is not None:
        raise JobError(problem)
    if spec.ray_address and spec.backend != "ray":
        raise JobError(f"{src}: ray_address: a Ray cluster's address, only with backend 'ray'")
    return spec


def _kept_runs(
    runs: list[CampaignRun], jobs: dict[Path, Job], kept: Sequence[RunResult]
) -> frozenset[CampaignRun]:
    """The runs of ``runs`` that the run digests ``kept`` stand for (:func:`load_campaign`)."""
    by_key = {(r.job_name, r.method, r.seed): r for r in runs}
    found: set[CampaignRun] = set()
    for result in kept:
        run = by_key.get((result.group, result.method, result.seed))
        if run is None:
            continue
        digest = result.store
        if not result.job_toml:
            raise JobError(f"{digest}: records no job, so it cannot stand for {run.label}")
        expected = _spelled_out(
            jobs[run.job_file].with_overrides(
                method=run.method, seed=run.seed, generations=run.generations
            )
        )
        ran = _spelled_out(parse_job(result.job_toml, str(digest)))
        if replace(ran, generations=expected.generations) != expected:
            key, theirs, ours = _first_difference(ran, expected)
            raise JobError(
                f"{digest}: ran another job than the campaign's {run.label} ({key}: "
                f"{theirs!r} there, {ours!r} in {run.job_file})"
            )
        if result.generations >= run.generations:
            found.add(run)
    return frozenset(found)


def _spelled_out(job: Job) -> Job:
    """``job`` with its environment's defaulted options written out, so that a job file that
    later spelled a default out still matches the runs made before, and with the keys its
    method never reads at their defaults (``search.position_descriptor`` outside ``ns``), so
    that a job file that later set one for ``ns`` still matches the other methods' runs."""
    from taxons.envs.registry import options_with_defaults

    env = job.environment
    search = job.search
    if METHODS[job.method].descriptor != "position":
        search = replace(search, position_descriptor=SearchConfig().position_descriptor)
    return replace(
        job,
        search=search,
        environment=replace(env, options=options_with_defaults(env.name, env.options)),
    )


def _first_difference(a: Job, b: Job) -> tuple[str, object, object]:
    """The first job key (dotted, in the job file's order) whose value differs between
    ``a`` and ``b``, with both values (None where one lacks the key)."""

    def keys(job: Job) -> dict:
        flat = {}
        for key, value in job.to_table().items():
            if isinstance(value, dict):  # a table
                flat.update({f"{key}.{k}": v for k, v in value.items()})
            else:
                flat[key] = value
        return flat

    fa, fb = keys(a), keys(b)
    for key in dict.fromkeys([*fa, *fb]):
        if key != "generations" and fa.get(key) != fb.get(key):
            return key, fa.get(key), fb.get(key)
    raise AssertionError("the jobs are equal")


def _read_campaign_file(path: Path) -> dict:
    """The campaign file's TOML, its keys checked against the known ones."""
    src = str(path)
    try:
        raw = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise JobError(f"{src}: no such campaign file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise JobError(f"{src}: cannot read the campaign file: {exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise JobError(f"{src}: not valid TOML: {exc}") from None
    keys = {f.name for f in fields(CampaignFile)} | {"jobs", "methods", "seeds"}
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
    return raw


def _campaign_lists(raw: dict, src: str, seeds) -> tuple[list[str], list[str], list[int]]:
    """The file's ``jobs``, ``methods`` and ``seeds`` (``seeds`` overrides the file's: a
    count, seeds 0 to seeds - 1), checked."""
    jobs = raw.get("jobs")
    if not isinstance(jobs, list) or not jobs or not all(isinstance(j, str) for j in jobs):
        raise JobError(f"{src}: jobs: expected a non-empty list of job file paths")
    methods = raw.get("methods", list(METHODS))
    if not isinstance(methods, list) or not methods:
        raise JobError(f"{src}: methods: expected a non-empty list")
    for m in methods:
        if m not in METHODS:
            raise JobError(f"{src}: methods: unknown method {m!r} (known: {', '.join(METHODS)})")
    # twice in a list, two runs would share one store
    for key, values in (("jobs", jobs), ("methods", methods)):
        twice = sorted({v for v in values if values.count(v) > 1})
        if twice:
            raise JobError(
                f"{src}: {key}: {twice[0]!r} is listed twice (its runs would share stores)"
            )
    seeds = seeds if seeds is not None else raw.get("seeds", 20)
    if isinstance(seeds, int) and not isinstance(seeds, bool) and seeds > MAX_SEEDS:
        # 100000 had planned for a minute in silence: a campaign is runs on one machine
        raise JobError(f"{src}: seeds: {seeds} is more than a campaign runs, {MAX_SEEDS} at most")
    if isinstance(seeds, int) and not isinstance(seeds, bool) and seeds >= 1:
        seeds = list(range(seeds))
    if isinstance(seeds, list) and len(seeds) > MAX_SEEDS:
        raise JobError(f"{src}: seeds: {len(seeds)} seeds, more than a campaign runs ({MAX_SEEDS})")
    elif not (
        isinstance(seeds, list)
        and seeds
        and all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in seeds)
        and len(set(seeds)) == len(seeds)
    ):
        raise JobError(f"{src}: seeds: expected a positive count or a list of distinct seeds")
    return jobs, methods, seeds


def check_campaign(campaign: Campaign) -> None:
    """Checks, before anything runs, that every job of ``campaign`` can build its environment
    here, and that Ray is installed for the Ray backend.

    Raises:
        JobError: a job's environment cannot be built (the message names the job file).
        RayMissingError: the Ray backend without Ray installed.
    """
    from taxons.run.ray_pool import require_ray
    from taxons.run.resources import check_resources
    from taxons.run.validation import check_environment

    if campaign.store.exists() and not campaign.store.is_dir():
        raise JobError(f"{campaign.source}: store: {campaign.store} exists and is not a directory")
    budgets: dict[Path, set[int]] = {}
    for run in campaign.runs:
        budgets.setdefault(run.job_file, set()).add(run.generations)
    for job_file, generations in budgets.items():
        job = load_job(job_file)
        environment = check_environment(job, str(job_file))
        # each budget's memory before any run starts: a run that cannot fit is refused here,
        # not given up after max_failures attempts
        for budget in sorted(generations):
            check_resources(
                job.with_overrides(generations=budget),
                environment.spec,
                f"{campaign.source} ({job_file}, {budget} generations)",
                workers=campaign.workers_per_run,
            )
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
