import json

import h5py
import numpy as np
import pytest
from click.testing import CliRunner

from taxons.cli import main
from taxons.core.job import parse_job
from taxons.envs.maze import HardMaze
from taxons.tools.status import time_to_go
from tests.conftest import TINY_JOB, run_generations


def to_go(steps, target, *, interval=30, trained=(), trains=False, **kwargs):
    """:func:`time_to_go` of a history whose generations took ``steps`` seconds."""
    flags = np.zeros(len(steps), bool)
    flags[list(trained)] = True
    return time_to_go(
        np.cumsum(steps), flags, target=target, interval=interval, trains=trains, **kwargs
    )


def test_a_method_without_trainings_goes_at_its_recent_pace():
    assert to_go(np.full(10, 2.0), 20).seconds == pytest.approx(10 * 2.0)
    # a run that slowed (a resume on fewer workers, a larger archive): only the window counts
    slowed = np.r_[np.full(50, 1.0), np.full(30, 3.0)]
    assert to_go(slowed, 100).seconds == pytest.approx(20 * 3.0)
    assert to_go(slowed, 100, window=60).seconds == pytest.approx(20 * (30 + 90) / 60)
    assert to_go(slowed, 100).trainings == 0 and to_go(slowed, 100).training_seconds == 0


def test_trainings_are_counted_apart_from_generations_and_grow_as_they_grew():
    # 1 s a generation; the trainings (every 10) added 10, 12, 14, 16, 18 s: 0.2 s more a
    # generation, so the five left add 20, 22, 24, 26 and 28 s
    steps = np.ones(51)
    trained = [9, 19, 29, 39, 49]
    steps[trained] += [10, 12, 14, 16, 18]
    got = to_go(steps[:50], 100, interval=10, trained=trained, trains=True)
    assert (got.generations, got.trainings) == (50, 5)
    assert got.generation_seconds == pytest.approx(1.0)
    assert got.training_seconds == pytest.approx(20.0)
    assert got.seconds == pytest.approx(50 * 1.0 + 20 + 22 + 24 + 26 + 28)
    # (one pace over the last interval, as before, had said 50 x 2.8 = 140 s); a generation
    # later, the time to go is a generation's second less
    assert to_go(steps, 100, interval=10, trained=trained, trains=True).seconds == (
        pytest.approx(49 * 1.0 + 20 + 22 + 24 + 26 + 28)
    )


def test_the_pace_is_the_latest_session_s():
    # 100 generations at 10 s on one worker, then a resume at generation 100 on two: 5 s
    # after a first generation that pays the workers' start (30 s)
    steps = np.r_[np.full(100, 10.0), 30.0, np.full(9, 5.0)]
    assert to_go(steps, 200, session_start=100).seconds == pytest.approx(90 * 5.0)
    assert to_go(steps, 200).seconds == pytest.approx(90 * (30 + 9 * 5 + 20 * 10) / 30)
    # a session that has not timed a generation after its first: the whole history's pace
    assert to_go(steps[:101], 200, session_start=100).seconds == pytest.approx(99 * 10.0)


def test_a_time_to_go_is_zero_once_done_and_unknown_before_it_was_timed():
    assert to_go(np.ones(12), 12).seconds == 0.0
    assert to_go(np.ones(15), 12).seconds == 0.0
    assert to_go(np.array([4.0]), 12) is None
    assert to_go(np.array([]), 12) is None
    # a training is due and none has been timed: the generations are known, the time is not
    early = to_go(np.ones(5), 100, interval=10, trains=True)
    assert early.seconds is None and early.trainings == 10 and early.generation_seconds == 1.0


def test_status_says_how_long_a_stopped_run_has_to_go(tmp_path):
    job = parse_job(TINY_JOB).with_overrides(generations=6)
    path = tmp_path / "run"
    run_generations(job, HardMaze(steps=100), path, 3).store.close()
    listed = json.loads(CliRunner().invoke(main, ["status", str(path), "--json"]).output)
    assert listed["state"] == "stopped" and listed["generation"] == 3
    with h5py.File(path / "archive.h5") as f:
        wall, loss = f["history/wall_time"][()], f["history/ae_loss"][()]
    # generation 1 trained (every 2); 3 and 5 will
    left = time_to_go(wall, np.isfinite(loss), target=6, interval=2, trains=True)
    expected = left.seconds
    assert (left.generations, left.trainings) == (3, 2)
    assert expected > 0 and listed["seconds_to_go"] == pytest.approx(expected)
    assert listed["to_go"]["trainings"] == 2
    text = CliRunner().invoke(main, ["status", str(path)]).output
    assert expected < 60  # three generations of the tiny job
    assert f"to go: 3 generations and 2 trainings, about {expected:.0f} s of search" in text
    many = json.loads(CliRunner().invoke(main, ["status", str(tmp_path), "--json"]).output)
    (row,) = many["stores"]
    assert row["seconds_to_go"] == pytest.approx(expected)
    listing = CliRunner().invoke(main, ["status", str(tmp_path)]).output
    assert "(stopped), coverage" in listing and f"about {expected:.0f} s to go" in listing


@pytest.mark.parametrize(
    ("seconds", "text"),
    [(4.2, "4 s"), (59, "59 s"), (60, "1 min"), (4225, "70 min"), (5400, "1.5 h")],
)
def test_a_time_to_go_reads_in_seconds_minutes_or_hours(seconds, text):
    from taxons.cli.common import duration

    assert duration(seconds) == text
