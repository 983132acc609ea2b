import hashlib
import os
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from taxons.envs.maze import HardMaze
from taxons.run.pool import EvaluatorPool, PoolError, split
from tests.conftest import ROOT


def test_split_covers_everything_in_order():
    for n in (1, 5, 100, 101):
        for chunks in (1, 2, 3, 7, 200):
            parts = split(n, chunks)
            assert np.concatenate([np.arange(n)[s] for s in parts]).tolist() == list(range(n))
            sizes = [s.stop - s.start for s in parts]
            assert max(sizes) - min(sizes) <= 1


@pytest.fixture(scope="module")
def population():
    env = HardMaze(steps=300)
    params = env.initial_params(np.random.default_rng(0), 40)
    return params, env.evaluate(params)


def test_pool_matches_in_process(population):
    params, expected = population
    with EvaluatorPool(environment="maze", options={"steps": 300}, workers=2) as pool:
        got = pool.evaluate(params)
        assert pool.faults == 0
    assert np.array_equal(got.frames, expected.frames)
    assert np.array_equal(got.positions, expected.positions)


@pytest.mark.slow
def test_a_killed_worker_is_replaced_and_its_chunk_rerun(population):
    params, expected = population
    with EvaluatorPool(environment="maze", options={"steps": 300}, workers=2) as pool:
        pool.evaluate(params[:2])  # workers up
        big = np.repeat(params, 200, axis=0)  # long enough to be killed in the middle
        result = {}
        thread = threading.Thread(target=lambda: result.update(out=pool.evaluate(big)))
        thread.start()
        time.sleep(0.2)
        os.kill(pool.worker_pids()[0], signal.SIGKILL)
        thread.join(timeout=300)
        assert pool.faults == 1
        out = result["out"]
        assert np.array_equal(out.positions, np.repeat(expected.positions, 200, axis=0))
        assert np.array_equal(out.frames, np.repeat(expected.frames, 200, axis=0))
        # the pool goes on working
        assert np.array_equal(pool.evaluate(params).positions, expected.positions)


def test_a_worker_killed_while_idle_is_replaced(population):
    # the workers idle while the autoencoder trains; one killed then has already broken the
    # executor when the next population is submitted
    params, expected = population
    with EvaluatorPool(environment="maze", options={"steps": 300}, workers=2) as pool:
        pool.evaluate(params[:2])  # workers up
        victim = pool.worker_pids()[0]
        os.kill(victim, signal.SIGKILL)
        deadline = time.monotonic() + 30
        while victim in pool.worker_pids() and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(0.5)  # the executor's manager thread notices the death
        out = pool.evaluate(params)
        assert pool.faults == 1
        assert np.array_equal(out.positions, expected.positions)
        assert np.array_equal(out.frames, expected.frames)
        assert np.array_equal(pool.evaluate(params).positions, expected.positions)


def test_a_worker_dying_inside_evaluate(population, tmp_path):
    params, expected = population
    marker = tmp_path / "kill"
    marker.touch()
    options = {"steps": 300, "marker": str(marker)}
    with EvaluatorPool(environment="tests.fault_env:KillOnce", options=options, workers=2) as pool:
        out = pool.evaluate(params)
        assert pool.faults == 1
    assert np.array_equal(out.positions, expected.positions)
    assert np.array_equal(out.frames, expected.frames)


@pytest.mark.slow
def test_a_hung_worker_is_replaced_after_the_timeout(population, tmp_path):
    params, expected = population
    marker = tmp_path / "hang"
    marker.touch()
    options = {"steps": 300, "marker": str(marker)}
    with EvaluatorPool(
        environment="tests.fault_env:HangOnce", options=options, workers=2, timeout=3.0
    ) as pool:
        start = time.monotonic()
        out = pool.evaluate(params)
        assert pool.faults == 1
        assert time.monotonic() - start < 60
    assert np.array_equal(out.positions, expected.positions)


def test_persistent_failure_raises(population, tmp_path):
    params, _ = population
    marker = tmp_path / "hang"
    marker.touch()
    # one chunk, no retry allowed: the single hang is fatal
    with EvaluatorPool(
        environment="tests.fault_env:HangOnce",
        options={"steps": 300, "marker": str(marker)},
        workers=1,
        chunks_per_worker=1,
        timeout=1.0,
        max_retries=0,
    ) as pool:
        with pytest.raises(PoolError, match="failed 1 times"):
            pool.evaluate(params)


@pytest.mark.slow
def test_the_timeout_does_not_count_the_workers_start(population):
    # workers that take 8 s to build their simulator, a 4 s timeout for a population that
    # takes well under that even on a loaded machine (the first evaluation includes numba's
    # loading of the compiled simulator): no fault (the clock used to start before the
    # workers were up)
    params, expected = population
    options = {"steps": 300, "start_delay": 8.0, "main_pid": os.getpid()}
    with EvaluatorPool(
        environment="tests.fault_env:SlowStart", options=options, workers=2, timeout=4.0
    ) as pool:
        out = pool.evaluate(params)
        assert pool.faults == 0
    assert np.array_equal(out.positions, expected.positions)


def test_workers_that_cannot_start_are_one_clear_error():
    options = {"steps": 300, "start_delay": 30.0, "main_pid": os.getpid()}
    with pytest.raises(PoolError, match=r"the 2 workers did not start within 1 s \(timed out"):
        EvaluatorPool(
            environment="tests.fault_env:SlowStart", options=options, workers=2, startup_timeout=1
        )


def _pool_in_a_process(environment: str, options: dict, **pool) -> subprocess.Popen:
    """A process that makes an EvaluatorPool, prints "ready", evaluates the test population
    and prints its faults and a digest of the outcome (a hang shows as no answer)."""
    script = f"""
import hashlib, numpy as np
from taxons.envs.maze import HardMaze
from taxons.run.pool import EvaluatorPool
params = HardMaze(steps=300).initial_params(np.random.default_rng(0), 40)
with EvaluatorPool(environment={environment!r}, options={options!r}, workers=2, **{pool!r}) as p:
    print("ready", flush=True)
    out = p.evaluate(params)
    digest = hashlib.sha256(out.frames.tobytes() + out.positions.tobytes()).hexdigest()
    print("faults", p.faults, digest, flush=True)
"""
    return subprocess.Popen(
        [sys.executable, "-c", script],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    )


def _answer(proc: subprocess.Popen, timeout: float) -> tuple[int, str]:
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
        raise AssertionError(f"the pool hung: {out} {err[-2000:]}") from None
    assert proc.returncode == 0, err[-2000:]
    _, faults, digest = out.split()[-3:]
    return int(faults), digest


def _digest(outcome) -> str:
    return hashlib.sha256(outcome.frames.tobytes() + outcome.positions.tobytes()).hexdigest()


@pytest.mark.slow
def test_a_run_stopped_longer_than_the_timeout_keeps_its_workers(population):
    # Ctrl-Z, then fg: the workers only waited for this process to read their results. On the
    # plain clock the stop passed the timeout, and the pool killed its workers as hung.
    _, expected = population
    proc = _pool_in_a_process(
        "tests.fault_env:SlowEvaluate", {"steps": 300, "delay": 1.0}, timeout=4.0
    )
    assert proc.stdout.readline().strip() == "ready"
    time.sleep(0.3)  # the first chunks are out
    proc.send_signal(signal.SIGSTOP)
    time.sleep(8.0)
    proc.send_signal(signal.SIGCONT)
    faults, digest = _answer(proc, timeout=120)
    assert faults == 0
    assert digest == _digest(expected)


@pytest.mark.slow
def test_a_worker_killed_while_sending_its_result_does_not_hang_the_pool(population, tmp_path):
    # the executor's manager thread waits, inside the torn message, for bytes that never come;
    # replacing the workers must end that wait, not join the thread for ever
    _, expected = population
    marker = tmp_path / "torn"
    marker.touch()
    proc = _pool_in_a_process(
        "tests.fault_env:TornResultOnce", {"steps": 300, "marker": str(marker)}, timeout=3.0
    )
    faults, digest = _answer(proc, timeout=120)
    assert not marker.exists()
    assert faults == 1
    assert digest == _digest(expected)


def test_a_worker_killed_while_it_starts_is_started_again(population, tmp_path):
    params, expected = population
    marker = tmp_path / "die"
    marker.touch()
    options = {"steps": 300, "marker": str(marker), "main_pid": os.getpid()}
    with EvaluatorPool(environment="tests.fault_env:DieAtStart", options=options, workers=2) as p:
        got = p.evaluate(params)
    assert not marker.exists()
    assert np.array_equal(got.positions, expected.positions)


def test_workers_that_die_at_every_start_are_one_clear_error():
    options = {"steps": 300, "main_pid": os.getpid()}
    with pytest.raises(PoolError, match="died while building the environment, 2 times in a row"):
        EvaluatorPool(
            environment="tests.fault_env:DieAtStart", options=options, workers=2, max_retries=1
        )
