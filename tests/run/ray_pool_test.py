"""The Ray backend: a local Ray instance (``ray.init(num_cpus=2)``) stands in for a cluster.

Marked ``ray`` and skipped where Ray is not installed, so the rest of the suite runs without
it; except the last test, which checks what a user without Ray is told.
"""

import os
import signal
import sys
import time

import h5py
import numpy as np
import pytest

from taxons.envs.maze import HardMaze
from tests.conftest import ROOT, SMOKE_JOB, run_taxons

ARCHIVE_FIELDS = ("params", "frames", "latents", "positions", "generation", "score", "metric")


@pytest.fixture(scope="module")
def ray_local():
    ray = pytest.importorskip("ray")
    # the actors import tests.fault_env, so they need the checkout on their path
    ray.init(
        num_cpus=2,
        include_dashboard=False,
        log_to_driver=False,
        runtime_env={"env_vars": {"PYTHONPATH": str(ROOT), "MUJOCO_GL": "egl"}},
    )
    yield ray
    ray.shutdown()


@pytest.fixture(scope="module")
def population():
    env = HardMaze(steps=300)
    params = env.initial_params(np.random.default_rng(0), 40)
    return params, env.evaluate(params)


def pool(**kwargs):
    from taxons.run.ray_pool import RayEvaluatorPool

    kwargs.setdefault("environment", "maze")
    kwargs.setdefault("options", {"steps": 300})
    return RayEvaluatorPool(**kwargs)


@pytest.mark.ray
@pytest.mark.parametrize("workers", [None, 3])
def test_ray_pool_matches_in_process(ray_local, population, workers):
    params, expected = population
    with pool(workers=workers) as p:
        assert p.workers == (workers or 2)  # default: one actor per CPU of the cluster
        got = p.evaluate(params)
        assert p.faults == 0
    assert np.array_equal(got.frames, expected.frames)
    assert np.array_equal(got.positions, expected.positions)


@pytest.mark.ray
def test_a_dying_actor_is_replaced_and_its_chunk_run_again(ray_local, population, tmp_path):
    params, expected = population
    marker = tmp_path / "kill"
    marker.touch()
    options = {"steps": 300, "marker": str(marker)}
    with pool(environment="tests.fault_env:KillOnce", options=options, workers=2) as p:
        before = set(p.actor_pids())
        got = p.evaluate(params)
        assert p.faults == 1 and not marker.exists()
        after = set(p.actor_pids())
        assert len(after) == 2 and len(after - before) == 1  # one new actor
        again = p.evaluate(params)
    for outcome in (got, again):
        assert np.array_equal(outcome.frames, expected.frames)
        assert np.array_equal(outcome.positions, expected.positions)


@pytest.mark.ray
def test_an_actor_killed_while_idle_is_replaced(ray_local, population):
    # the actors idle while the autoencoder trains; a call on a dead actor fails at get time
    params, expected = population
    with pool(workers=2) as p:
        p.evaluate(params[:2])
        os.kill(p.actor_pids()[0], signal.SIGKILL)
        time.sleep(1.0)
        got = p.evaluate(params)
        assert p.faults == 1
    assert np.array_equal(got.frames, expected.frames)
    assert np.array_equal(got.positions, expected.positions)


@pytest.mark.slow
@pytest.mark.ray
def test_a_hung_actor_is_replaced_after_the_timeout(ray_local, population, tmp_path):
    params, expected = population
    marker = tmp_path / "hang"
    marker.touch()
    options = {"steps": 300, "marker": str(marker)}
    with pool(environment="tests.fault_env:HangOnce", options=options, workers=2, timeout=5.0) as p:
        got = p.evaluate(params)
        assert p.faults == 1
    assert np.array_equal(got.positions, expected.positions)


@pytest.mark.slow
@pytest.mark.ray
def test_the_timeout_does_not_count_the_actors_start(ray_local, population):
    params, expected = population
    # the start is twice the timeout, and the timeout is many times a chunk's evaluation even
    # on a loaded machine. At 1 s a chunk timed out with 5 processes on 2 cores; at 4 s one
    # timed out in CI when, without the ray mark, this test ran outside the ray group and
    # started a second Ray instance of its own beside the other tests.
    options = {"steps": 300, "start_delay": 16.0, "main_pid": os.getpid()}
    with pool(
        environment="tests.fault_env:SlowStart", options=options, workers=2, timeout=8.0
    ) as p:
        got = p.evaluate(params)
        assert p.faults == 0
    assert np.array_equal(got.positions, expected.positions)


def read_archive(store):
    with h5py.File(store / "archive.h5", "r") as f:
        return {name: f["archive"][name][()] for name in ARCHIVE_FIELDS}, f["history"]["coverage"][
            ()
        ]


@pytest.mark.ray
@pytest.mark.slow
def test_a_run_on_ray_gives_the_local_pools_archive_and_resumes(ray_local, tmp_path):
    # the command joins the running instance by its address, as a driver joins a cluster
    address = ray_local.get_runtime_context().gcs_address
    local, on_ray = tmp_path / "local", tmp_path / "ray"
    done = run_taxons("start", SMOKE_JOB, "--store", local, "--quiet", "--workers", "2")
    assert done.returncode == 0, done.stderr
    ray = ("--backend", "ray", "--address", address)
    first = run_taxons("start", SMOKE_JOB, "--store", on_ray, "--quiet", *ray, "--generations", 6)
    assert first.returncode == 0, first.stderr
    assert "Ray: 2 actors" in first.stderr
    rest = run_taxons("resume", on_ray, "--quiet", *ray, "--generations", 12)
    assert rest.returncode == 0, rest.stderr
    (a, coverage_a), (b, coverage_b) = read_archive(local), read_archive(on_ray)
    for name in ARCHIVE_FIELDS:
        assert np.array_equal(a[name], b[name]), name
    assert np.array_equal(coverage_a, coverage_b)


BLOCK_RAY = (
    "import sys; sys.modules['ray'] = None; sys.argv[0] = 'taxons'; "
    "from taxons.cli import main; main()"
)


@pytest.mark.slow
def test_without_ray_the_backend_says_how_to_install_it(tmp_path):
    store = tmp_path / "run"
    import subprocess

    def taxons(*args):
        return subprocess.run(
            [sys.executable, "-c", BLOCK_RAY, *map(str, args)], capture_output=True, text=True
        )

    refused = taxons("start", SMOKE_JOB, "--store", store, "--backend", "ray")
    assert refused.returncode == 2
    assert "pip install 'taxons[ray]'" in refused.stderr
    assert refused.stderr.count("\n") == 1  # one line, no traceback
    assert not store.exists()
    # a run stopped early, then asked to go on through Ray: refused, the store untouched
    small = taxons("start", SMOKE_JOB, "--store", store, "--quiet", "--generations", 2)
    assert small.returncode == 0, small.stderr
    before = {p: p.read_bytes() for p in store.rglob("*") if p.is_file()}
    refused = taxons("resume", store, "--backend", "ray", "--generations", 4)
    assert refused.returncode == 2 and "pip install 'taxons[ray]'" in refused.stderr
    assert {p: p.read_bytes() for p in store.rglob("*") if p.is_file()} == before
    wrong = taxons("start", SMOKE_JOB, "--store", tmp_path / "x", "--address", "auto")
    assert wrong.returncode == 2 and "--address" in wrong.stderr
