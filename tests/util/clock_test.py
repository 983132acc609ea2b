import pytest

from taxons.util import clock
from taxons.util.clock import AwakeDeadline


@pytest.fixture
def now(monkeypatch):
    """A monotonic clock the test moves by hand: ``now[0]``."""
    t = [100.0]
    monkeypatch.setattr(clock.time, "monotonic", lambda: t[0])
    return t


def test_awake_time_spends_the_budget_in_full(now):
    deadline = AwakeDeadline(5.0, tick=1.0, slack=1.0)
    for _ in range(4):
        assert deadline.wait_time() == 1.0 and not deadline.expired
        now[0] += 1.0
    assert deadline.wait_time() == 1.0  # one second left
    now[0] += 1.5  # a wait that woke late, within the slack
    assert deadline.expired and deadline.spent == pytest.approx(5.5)
    assert deadline.wait_time() == 0.0


def test_a_stop_counts_as_one_late_tick(now):
    deadline = AwakeDeadline(5.0, tick=1.0, slack=1.0)
    now[0] += 3600.0  # stopped for an hour between two looks at the clock
    assert deadline.spent == pytest.approx(2.0)
    assert not deadline.expired and deadline.wait_time() == 1.0
    for _ in range(3):
        now[0] += 1.0
        deadline.wait_time()  # each wait looks at the clock
    assert deadline.expired


def test_the_last_wait_is_what_is_left(now):
    deadline = AwakeDeadline(2.5, tick=1.0)
    now[0] += 2.0
    assert deadline.wait_time() == pytest.approx(0.5)


def test_without_a_budget_waits_block_and_nothing_expires(now):
    deadline = AwakeDeadline(None)
    now[0] += 1e6
    assert deadline.wait_time() is None and not deadline.expired


def test_a_negative_budget_is_refused():
    with pytest.raises(ValueError, match="seconds must be >= 0"):
        AwakeDeadline(-1.0)


def test_time_the_workers_waited_for_a_cpu_is_not_spent(now):
    waited = [0.0]
    deadline = clock.AwakeDeadline(5.0, starved=lambda: waited[0])
    for _ in range(8):  # 8 s awake, of which the workers were starved 0.75 s a second
        now[0] += 1.0
        waited[0] += 0.75
        assert not deadline.expired
    assert deadline.spent == pytest.approx(2.0)
    for second in range(3):  # then a hang: asleep, waiting for nothing
        now[0] += 1.0
        assert deadline.expired == (second == 2)


def test_run_queue_wait_reads_the_slowest_live_process(tmp_path):
    import os
    import subprocess
    import sys

    gone = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True
    ).stdout
    wait = clock.RunQueueWait([os.getpid(), int(gone)])
    first = wait()
    sum(range(10**6))  # this process runs (and may wait); the one that is gone counts nothing
    assert wait() >= first >= 0.0
