"""What ``taxons status`` reports of a store, or of every store under a directory: where a
run stands (done, running or stopped), its figures now and after chosen generations, where
its search time went, the machines it ran on, and whether its checkpoint is whole.

Only reads: a live run's store is read as it is written (HDF5 SWMR).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from taxons.core.job import JobError
from taxons.io.checkpoint import CHECKPOINT_DIR, checkpoint_problem
from taxons.io.store import Store, StoreError, StoreLock
from taxons.util.provenance import describe as describe_provenance

__all__ = [
    "TIME_PARTS",
    "StoreStatus",
    "checkpoint_damage",
    "provenance_lines",
    "run_state",
    "seconds_to_go",
    "status_of_many",
    "store_status",
]

#: the parts of a generation's time the history keeps (``time_<part>``)
TIME_PARTS = ("evaluate", "autoencoder", "novelty", "store", "checkpoint")


def run_state(store_dir: Path, generation: int, target: int) -> str:
    """``"done"`` once the budget is reached, ``"running"`` while a process holds the store's
    lock, ``"stopped"`` otherwise (resumable with ``taxons resume``)."""
    if generation >= target:
        return "done"
    try:
        StoreLock.check_free(store_dir)
    except StoreError:
        return "running"
    return "stopped"


def seconds_to_go(
    wall_time: np.ndarray, target: int, window: int, session_start: int = 0
) -> float | None:
    """The search seconds a run still needs to reach ``target`` generations, at the pace of
    its last ``window`` generations: 0 once done, None before it has two generations to time.
    ``wall_time`` is the history's (search seconds since the run started, over every session,
    so a stop's idle hours count nothing). The pace is taken within the session that started
    at generation ``session_start`` once it has timed a generation after its first (which
    carries the workers' start), since a resume on another worker count or machine changes
    it; before that, over the whole history.

    A pace, not a promise: TAXONS's trainings grow with its archive, so its later generations
    cost more. A window of one training interval counts one training.
    """
    done = len(wall_time)
    if done >= target:
        return 0.0
    since = session_start if done - session_start >= 2 else 0
    span = min(window, done - 1 - since)
    if span < 1:
        return None
    pace = (float(wall_time[-1]) - float(wall_time[-1 - span])) / span
    return pace * (target - done)


def _time_to_go(job, wall_time: np.ndarray, sessions: list[dict]) -> float | None:
    """:func:`seconds_to_go` of a store's history: over one training interval, within the
    latest session (from generation 0 for a store without session records)."""
    start = int(sessions[-1]["generation"]) if sessions else 0
    return seconds_to_go(wall_time, job.generations, job.autoencoder.train_interval, start)


def checkpoint_damage(store_dir: Path) -> str | None:
    """What is wrong with the store's checkpoint, or None when it is whole."""
    damage = checkpoint_problem(store_dir / CHECKPOINT_DIR)
    try:
        StoreLock.check_free(store_dir)
    except StoreError:
        # a live run may have replaced its checkpoint between the two reads: look again
        damage = damage and checkpoint_problem(store_dir / CHECKPOINT_DIR)
    return damage


def provenance_lines(sessions: list[dict]) -> list[str]:
    """What changes a run's bits, one line per distinct platform (a resume on another
    machine or with other packages shows as a second line)."""
    if not sessions:
        return ["ran on: not recorded (a store made before taxons recorded what it ran on)"]
    seen: dict[str, list[int]] = {}
    for record in sessions:
        seen.setdefault(describe_provenance(record), []).append(int(record["generation"]))
    return [
        f"ran on (sessions from generation {', '.join(str(g) for g in starts)}): {line}"
        for line, starts in seen.items()
    ]


@dataclass
class StoreStatus:
    """Where one run stands.

    Attributes:
        summary: the store's summary (``generation``, ``evaluations``, ``archive_size``,
            ``coverage``, NaN without ground truth).
        identity: the run's method, environment, seed and run id.
        generations: the run's budget.
        state: :func:`run_state`.
        time: the search's seconds in all (``seconds``) and per part (:data:`TIME_PARTS`).
        to_go: :func:`seconds_to_go` over one training interval of the latest session.
        at: the figures after each generation asked for that the store holds.
        beyond: the generations asked for that it does not hold yet.
        provenance: one record per session.
        checkpoint_problem: :func:`checkpoint_damage`.
    """

    summary: dict
    identity: dict
    generations: int
    state: str
    time: dict
    to_go: float | None = None
    at: list[dict] = field(default_factory=list)
    beyond: list[int] = field(default_factory=list)
    provenance: list[dict] = field(default_factory=list)
    checkpoint_problem: str | None = None

    def as_json(self) -> dict:
        """One JSON object (no NaN: a run without ground truth gives its coverage as null)."""
        summary = dict(self.summary)
        points = [dict(p) for p in self.at]
        for record in (summary, *points):
            if math.isnan(record["coverage"]):
                record["coverage"] = None
        return {
            **summary,
            "generations": self.generations,
            "state": self.state,
            **self.identity,
            "time": self.time,
            "seconds_to_go": self.to_go,
            "provenance": self.provenance,
            **({"at": points} if points else {}),
            "checkpoint_problem": self.checkpoint_problem,
        }


def store_status(store_dir: Path, at: tuple[int, ...] = ()) -> StoreStatus:
    """The status of the store in ``store_dir``, with its figures after each of ``at``.

    Raises:
        StoreError, JobError: not a store, or one that cannot be read.
    """
    with Store.open(store_dir) as store:
        summary = store.summary()
        identity = store.identity
        history = store.history()
        sessions = store.provenance
        job = store.job
    target = job.generations
    done = len(history["generation"])
    timing = {
        "seconds": float(history["wall_time"][-1]) if done else 0.0,
        **{part: float(np.sum(history[f"time_{part}"])) for part in TIME_PARTS},
    }
    points = [
        {
            "generation": g,
            "evaluations": int(history["evaluations"][g - 1]),
            "archive_size": int(history["archive_size"][g - 1]),
            "coverage": float(history["coverage"][g - 1]),
        }
        for g in at
        if g <= done
    ]
    return StoreStatus(
        summary=summary,
        identity=identity,
        generations=target,
        state=run_state(store_dir, done, target),
        time=timing,
        to_go=_time_to_go(job, history["wall_time"], sessions),
        at=points,
        beyond=[g for g in at if g > done],
        provenance=sessions,
        checkpoint_problem=checkpoint_damage(store_dir),
    )


def status_of_many(stores: list[Path]) -> dict:
    """One row per store (or its error), with :func:`seconds_to_go` over one training
    interval, and the generations done of all the budgets."""
    rows, done, todo = [], 0, 0
    for path in stores:
        try:
            with Store.open(path) as store:
                summary = store.summary()
                job = store.job
                target = job.generations
                wall = store.history()["wall_time"]
                to_go = _time_to_go(job, wall, store.provenance)
        except (StoreError, JobError) as exc:
            rows.append({"store": str(path), "error": str(exc)})
            continue
        g = summary["generation"]
        done, todo = done + min(g, target), todo + target
        rows.append(
            {
                "store": str(path),
                "generation": g,
                "generations": target,
                "state": run_state(path, g, target),
                "coverage": None if math.isnan(summary["coverage"]) else summary["coverage"],
                "seconds": float(wall[-1]) if len(wall) else 0.0,
                "seconds_to_go": to_go,
            }
        )
    return {"stores": rows, "generations_done": done, "generations": todo}
