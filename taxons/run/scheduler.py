"""Running a campaign: one scheduler over a backend, and the body of one run.

:func:`schedule` runs every unfinished run of a campaign
(:class:`~taxons.run.campaign.Campaign`) on a :class:`Backend` (this machine's child
processes, :class:`LocalBackend`; Ray actors, :class:`taxons.run.ray_campaign.RayBackend`):
as many at once as the backend takes, in the plan's order (seed by seed); a failed run is
resumed from its checkpoint up to ``max_failures`` attempts, then given up; SIGINT or
SIGTERM stop every run after its generation in flight, a second signal at once. Both
backends run :func:`execute_run`: the run started or resumed and its session driven by
:func:`taxons.run.session.run_session`, as ``taxons start`` and ``resume`` do, with its
progress in ``STORE/logs/``. Every backend gives the same :class:`CampaignResult`.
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
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from queue import Empty, Queue
from typing import Protocol, TextIO

from taxons.core.job import JobError, load_job
from taxons.run.campaign import Campaign, CampaignRun, generations_done, resumes

__all__ = [
    "Backend",
    "CampaignResult",
    "LocalBackend",
    "PARENT_ENV",
    "child_command",
    "child_main",
    "die_with_parent",
    "execute_run",
    "run_campaign",
    "run_spec",
    "schedule",
]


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


def inherit_autogroup(pid: int) -> None:
    """Gives process ``pid``, the leader of a session of its own, this process's autogroup
    nice value. Linux schedules sessions against each other by their autogroup's nice, not by
    their processes' own: a child started in a new session (so that the terminal's Ctrl-C
    does not reach it) had nice 0 there, and a campaign started with ``nice`` or a lowered
    autogroup took its share of the cores from the user's work all the same. Nothing where the
    kernel has no autogroups (or another system)."""
    try:
        mine = Path("/proc/self/autogroup").read_text()
        nice = int(mine.rsplit("nice", 1)[1])
        Path(f"/proc/{pid}/autogroup").write_text(str(nice))
    except (OSError, ValueError, IndexError):
        pass


def wait_for_store(run: CampaignRun, stopped: list[int], echo: Callable[[str], None]) -> None:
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

    from taxons.run.control import ProgressLines
    from taxons.run.session import RunComplete, open_run, resume_run, run_session
    from taxons.run.validation import RunError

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
            run = open_run(job, store, source=spec["job_file"], workers=spec["workers"])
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
    lines = ProgressLines(total)

    def progress(report) -> None:
        done = report.generation + 1
        if lines.due(done):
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
    from taxons.run.control import StopRequest

    die_with_parent()
    spec = json.loads(sys.argv[1])
    stop = StopRequest()
    stop.install()
    result = execute_run(spec, sys.stderr, stop)
    sys.stderr.flush()
    if result["status"] == "stopped":
        sys.exit(128 + (stop.signal or signal.SIGTERM))
    sys.exit(0 if result["status"] == "done" else result.get("code", 1))


_CHILD = "from taxons.run.scheduler import child_main; child_main()"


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


@dataclass
class _Tally:
    """What :func:`schedule` makes of each run's result: done, stopped, or failed and queued
    again from its checkpoint until ``max_failures``."""

    campaign: Campaign
    queue: deque
    finished: list
    echo: Callable[[str], None]
    failures: dict = field(default_factory=dict)
    failed: list = field(default_factory=list)

    def record(self, run: CampaignRun, result: dict, seconds: float, *, stopping: bool) -> None:
        echo, campaign = self.echo, self.campaign
        if result["status"] == "done":
            self.finished.append(run)
            count = f"[{len(self.finished)}/{len(campaign.runs)}]"
            echo(f"{count} {run.label}: done in {seconds:.0f} s")
        elif result["status"] == "stopped" or stopping:
            echo(f"{run.label}: stopped; it resumes when the campaign is run again")
        else:
            failures = self.failures
            failures[run] = failures.get(run, 0) + 1
            log = run_spec(campaign, run)["log"]
            if failures[run] >= campaign.max_failures:
                self.failed.append((run, f"{result['message']}\n{_tail(log)}"))
                echo(f"{run.label}: failed {failures[run]} times; given up")
            else:
                echo(
                    f"{run.label}: failed ({result['message']}); resuming it from its "
                    f"checkpoint (attempt {failures[run] + 1} of {campaign.max_failures})"
                )
                self.queue.appendleft(run)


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
        is_done = run in campaign.kept or (done is not None and done >= run.generations)
        (finished if is_done else queue).append(run)
    where, how = backend.where()
    kept = f" ({len(campaign.kept)} kept as run digests)" if campaign.kept else ""
    echo(
        f"campaign {campaign.name!r}{where}: {len(campaign.runs)} runs, {len(finished)} "
        f"finished{kept}, {len(queue)} to run, {how}, into {campaign.store}"
    )
    active: dict[CampaignRun, float] = {}  # run -> its start
    tally = _Tally(campaign, queue, finished, echo)
    failed = tally.failed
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
                tally.record(run, result, seconds, stopping=bool(stopped))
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
        wait_for_store(run, self.stopping, self.echo)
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
                inherit_autogroup(child.pid)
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
