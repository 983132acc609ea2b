"""What ``taxons status`` reports of a store, or of every store under a directory: where a
run stands (done, running or stopped), its figures now and after chosen generations, where
its search time went, the machines it ran on, and whether its checkpoint is whole.

Only reads: a live run's store is read as it is written (HDF5 SWMR).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from taxons.core.job import JobError
from taxons.core.methods import METHODS, training_due
from taxons.io.checkpoint import CHECKPOINT_DIR, checkpoint_problem
from taxons.io.store import Store, StoreError, StoreLock
from taxons.util.provenance import describe as describe_provenance

__all__ = [
    "TIME_PARTS",
    "StoreStatus",
    "checkpoint_damage",
    "provenance_lines",
    "run_state",
    "ToGo",
    "time_to_go",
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


@dataclass(frozen=True)
class ToGo:
    """What a run still needs at its recent pace, with its generations and its trainings
    counted apart (both are known from the budget), since one training costs tens of
    generations and grows with the archive: a single pace over both jumped at every training.

    Attributes:
        seconds: search seconds to the budget; None while a training is due and none has been
            timed yet.
        generations: generations left.
        trainings: trainings among them (every ``train_interval``, for the methods that
            train).
        generation_seconds: a generation without a training, at the recent pace.
        training_seconds: what the next training adds to its generation (None before one
            was timed; 0 for a method that does not train).
    """

    seconds: float | None
    generations: int
    trainings: int
    generation_seconds: float
    training_seconds: float | None


#: the latest trainings whose growth is extrapolated to the ones left
TRAININGS_SEEN = 5


def time_to_go(
    wall_time: np.ndarray,
    trained: np.ndarray,
    *,
    target: int,
    interval: int,
    trains: bool,
    session_start: int = 0,
    window: int = 30,
) -> ToGo | None:
    """:class:`ToGo` of a run whose history holds ``wall_time`` (search seconds since the run
    started, every session's) and ``trained`` (whether each generation ended in a training);
    None before it has timed a generation without a training after its first.

    A generation's time is its ``wall_time`` step. The pace of a plain generation is the mean
    over the latest ``window`` generations without a training; a training's cost is its
    generation's time above that pace, and the cost of those left grows as it grew over the
    latest :data:`TRAININGS_SEEN` (trainings on the archive grow with it; never shrinking).
    Both are taken within the session that started at generation ``session_start`` once it
    has timed them (a resume on another machine or worker count changes the pace), else over
    the whole history. The first generation of a session, which carries the workers' start,
    is never counted.
    """
    done = len(wall_time)
    left_training = [
        g for g in range(done, target) if training_due(g, interval=interval, trains=trains)
    ]
    if done >= target:
        return ToGo(0.0, 0, 0, 0.0, 0.0)
    steps = np.diff(np.asarray(wall_time, dtype=float))  # steps[i - 1]: generation i's time
    gens = np.arange(1, done)
    trained = np.asarray(trained, dtype=bool)[1:done]
    counted = gens != session_start

    def within(mask: np.ndarray) -> np.ndarray:
        mask = mask & counted
        session = mask & (gens > session_start)
        return session if session.any() else mask

    plain = within(~trained)
    if not plain.any():
        return None
    pace = float(np.mean(steps[plain][-window:]))
    training = None if left_training else 0.0
    extra_total = 0.0
    timed = within(trained)
    if trains and timed.any():
        at = gens[timed][-TRAININGS_SEEN:]
        extra = np.maximum(steps[timed][-TRAININGS_SEEN:] - pace, 0.0)
        slope = 0.0
        if len(at) >= 2 and at[-1] > at[0]:
            slope = max(0.0, float(extra[-1] - extra[0]) / float(at[-1] - at[0]))
        expected = [float(extra[-1]) + slope * (g - int(at[-1])) for g in left_training]
        training = expected[0] if expected else float(extra[-1])
        extra_total = float(np.sum(expected))
    left = target - done
    seconds = None if training is None else pace * left + extra_total
    return ToGo(seconds, left, len(left_training), pace, training)


def _time_to_go(job, history: dict, sessions: list[dict]) -> ToGo | None:
    """:func:`time_to_go` of a store's history, within the latest session (from generation 0
    for a store without session records)."""
    start = int(sessions[-1]["generation"]) if sessions else 0
    return time_to_go(
        history["wall_time"],
        np.isfinite(history["ae_loss"]),
        target=job.generations,
        interval=job.autoencoder.train_interval,
        trains=METHODS[job.method].trains,
        session_start=start,
    )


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
        to_go: :func:`time_to_go` in the latest session.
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
    to_go: ToGo | None = None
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
            "seconds_to_go": self.to_go.seconds if self.to_go else None,
            "to_go": dataclasses.asdict(self.to_go) if self.to_go else None,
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
        to_go=_time_to_go(job, history, sessions),
        at=points,
        beyond=[g for g in at if g > done],
        provenance=sessions,
        checkpoint_problem=checkpoint_damage(store_dir),
    )


def status_of_many(stores: list[Path]) -> dict:
    """One row per store (or its error), with its :func:`time_to_go` seconds, and the
    generations done of all the budgets."""
    rows, done, todo = [], 0, 0
    for path in stores:
        try:
            with Store.open(path) as store:
                summary = store.summary()
                job = store.job
                target = job.generations
                history = store.history()
                wall = history["wall_time"]
                to_go = _time_to_go(job, history, store.provenance)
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
                "seconds_to_go": to_go.seconds if to_go else None,
            }
        )
    return {"stores": rows, "generations_done": done, "generations": todo}
