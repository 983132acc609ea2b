import json

import h5py
import numpy as np
import pytest
from click.testing import CliRunner

from taxons.cli import main
from taxons.core.job import parse_job
from taxons.envs.maze import HardMaze
from taxons.tools.status import seconds_to_go
from tests.conftest import TINY_JOB, run_generations


def test_seconds_to_go_is_the_recent_pace_times_the_generations_left():
    steady = np.cumsum(np.full(10, 2.0))
    assert seconds_to_go(steady, 20, window=30) == pytest.approx(10 * 2.0)
    # a run that slowed (a resume on fewer workers, a larger archive): only the window counts
    slowed = np.cumsum(np.r_[np.full(50, 1.0), np.full(30, 3.0)])
    assert seconds_to_go(slowed, 100, window=30) == pytest.approx(20 * 3.0)
    assert seconds_to_go(slowed, 100, window=60) == pytest.approx(20 * (30 + 90) / 60)


def test_seconds_to_go_takes_the_pace_of_the_latest_session():
    # 100 generations at 10 s on one worker, then a resume at generation 100 on two: 5 s
    # after a first generation that pays the workers' start (30 s)
    steps = np.r_[np.full(100, 10.0), 30.0, np.full(9, 5.0)]
    wall = np.cumsum(steps)
    assert seconds_to_go(wall, 200, window=30, session_start=100) == pytest.approx(90 * 5.0)
    assert seconds_to_go(wall, 200, window=30) == pytest.approx(90 * (30 + 9 * 5 + 20 * 10) / 30)
    # a session that has not timed a generation after its first: the whole history's pace
    assert seconds_to_go(wall[:101], 200, window=30, session_start=100) == pytest.approx(
        99 * (30 + 29 * 10) / 30
    )


def test_seconds_to_go_is_zero_once_done_and_unknown_before_two_generations():
    assert seconds_to_go(np.cumsum(np.ones(12)), 12, window=30) == 0.0
    assert seconds_to_go(np.cumsum(np.ones(15)), 12, window=30) == 0.0
    assert seconds_to_go(np.array([4.0]), 12, window=30) is None
    assert seconds_to_go(np.array([]), 12, window=30) is None


def test_status_says_how_long_a_stopped_run_has_to_go(tmp_path):
    job = parse_job(TINY_JOB).with_overrides(generations=6)
    path = tmp_path / "run"
    run_generations(job, HardMaze(steps=100), path, 3).store.close()
    listed = json.loads(CliRunner().invoke(main, ["status", str(path), "--json"]).output)
    assert listed["state"] == "stopped" and listed["generation"] == 3
    with h5py.File(path / "archive.h5") as f:
        wall = f["history/wall_time"][()]
    expected = seconds_to_go(wall, 6, job.autoencoder.train_interval)
    assert expected > 0 and listed["seconds_to_go"] == pytest.approx(expected)
    text = CliRunner().invoke(main, ["status", str(path)]).output
    assert expected < 60  # three generations of the tiny job
    assert f"to go: 3 generations, about {expected:.0f} s of search" in text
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
    from taxons.cli.stores import _duration

    assert _duration(seconds) == text
