"""Campaigns on Ray (taxons.run.ray_campaign), on a real cluster of three nodes on this machine:
a head with no CPU (the driver's) and two nodes of one CPU each (ray.cluster_utils.Cluster).

Every test compares its stores, run for run, with the local campaign's, made once.
"""

import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from taxons.io.store import ARCHIVE_FIELDS, Store
from tests.conftest import ROOT, TINY_JOB, wait_for_generation

pytestmark = [pytest.mark.ray, pytest.mark.slow]

RAY = Path(sys.executable).with_name("ray")


def campaign_file(directory: Path, store: Path, methods=("taxons", "ns"), seeds=2) -> Path:
    job = directory / "tiny.toml"
    job.write_text(TINY_JOB.replace("generations = 4", "generations = 6"))
    path = directory / f"{store.name}.toml"
    path.write_text(
        f'name = "c"\njobs = ["tiny.toml"]\nmethods = {list(methods)!r}\n'.replace("'", '"')
        + f"seeds = {seeds}\nworkers_per_run = 1\nthreads_per_run = 1\nparallel = 2\n"
        f'store = "{store}"\n'
    )
    return path


def contents(path: Path) -> dict:
    with Store.open(path) as store:
        archive, history = store.archive(), store.history()
    kept = {k: v for k, v in history.items() if k != "wall_time" and not k.startswith("time_")}
    return {**{k: archive[k] for k in ARCHIVE_FIELDS}, **kept}


def assert_same_stores(a: Path, b: Path, runs: list[str]) -> None:
    for run in runs:
        x, y = contents(a / run), contents(b / run)
        for name in x:
            assert np.array_equal(x[name], y[name], equal_nan=True), (run, name)


def taxons(*args, **kwargs):
    return subprocess.Popen(
        [sys.executable, "-m", "taxons.cli", *map(str, args)],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        **kwargs,
    )


@pytest.fixture(scope="module")
def cluster():
    pytest.importorskip("ray")
    from ray.cluster_utils import Cluster

    env = {"MUJOCO_GL": "egl", "PYTHONPATH": str(ROOT)}
    os.environ.update(env)
    c = Cluster(initialize_head=True, head_node_args={"num_cpus": 0})
    nodes = [c.add_node(num_cpus=1) for _ in range(2)]
    c.wait_for_nodes()
    yield c, nodes
    c.shutdown()


@pytest.fixture(scope="module")
def local(tmp_path_factory):
    """The local campaign's stores: the reference every Ray campaign must equal."""
    directory = tmp_path_factory.mktemp("local")
    path = campaign_file(directory, directory / "stores")
    done = taxons("campaign", path)
    out, _ = done.communicate(timeout=600)
    assert done.returncode == 0, out
    return directory / "stores" / "tiny"


RUNS = [f"{m}/seed-{s}" for m in ("taxons", "ns") for s in (0, 1)]


def test_a_ray_campaign_gives_the_local_campaign_s_stores(cluster, local, tmp_path):
    c, _ = cluster
    path = campaign_file(tmp_path, tmp_path / "stores")
    done = taxons("campaign", path, "--backend", "ray", "--address", c.address)
    out, _ = done.communicate(timeout=600)
    assert done.returncode == 0, out
    assert "on Ray (3 nodes, 2 CPUs)" in out and "done: 4 runs" in out
    assert_same_stores(local, tmp_path / "stores" / "tiny", RUNS)
    # each run records itself as a local campaign's does
    assert all((tmp_path / "stores" / "tiny" / run / "run.rrd").stat().st_size for run in RUNS)


def test_a_killed_run_resumes_on_its_own_and_ends_the_same(cluster, local, tmp_path):
    c, _ = cluster
    path = campaign_file(tmp_path, tmp_path / "stores", methods=("taxons",), seeds=1)
    driver = taxons("campaign", path, "--backend", "ray", "--address", c.address)
    store = tmp_path / "stores" / "tiny" / "taxons" / "seed-0"
    wait_for_generation(store, 3, driver)
    log = tmp_path / "stores" / "logs" / "tiny-taxons-seed-0.log"
    pid = int(re.search(r"\(pid (\d+)\)", log.read_text()).group(1))
    os.kill(pid, signal.SIGKILL)  # the run's actor: its store's writer
    out, _ = driver.communicate(timeout=600)
    assert driver.returncode == 0, out
    assert "failed" in out and "resuming it from its checkpoint" in out and "done: 1 runs" in out
    starts = re.findall(r"from generation (\d+) to 6", log.read_text())
    assert starts[0] == "0" and int(starts[1]) >= 2, log.read_text()
    assert_same_stores(local, tmp_path / "stores" / "tiny", ["taxons/seed-0"])


def test_a_stopped_driver_started_again_finishes_the_campaign(cluster, local, tmp_path):
    c, _ = cluster
    path = campaign_file(tmp_path, tmp_path / "stores", methods=("taxons",))
    driver = taxons("campaign", path, "--backend", "ray", "--address", c.address)
    wait_for_generation(tmp_path / "stores" / "tiny" / "taxons" / "seed-0", 2, driver)
    driver.send_signal(signal.SIGTERM)
    out, _ = driver.communicate(timeout=300)
    assert driver.returncode == 128 + signal.SIGTERM, out
    assert "stopping every run after its generation" in out and "stopped; continue with" in out
    again = taxons("campaign", path, "--backend", "ray", "--address", c.address)
    out, _ = again.communicate(timeout=600)
    assert again.returncode == 0, out
    assert_same_stores(local, tmp_path / "stores" / "tiny", ["taxons/seed-0", "taxons/seed-1"])


def test_a_store_a_node_cannot_see_is_refused_before_anything_runs(cluster, tmp_path):
    c, _ = cluster
    if shutil.which("unshare") is None:
        pytest.skip("no unshare here to start a node in a mount namespace of its own")
    stores = tmp_path / "stores"
    stores.mkdir()
    # a third node in a mount namespace of its own, where the store directory is an empty
    # tmpfs: it sees another directory at the same path, as a node without the shared mount
    script = (
        f"mount -t tmpfs tmpfs {stores} && exec {RAY} start --address={c.address} "
        "--num-cpus=1 --block --disable-usage-stats"
    )
    blind = subprocess.Popen(
        ["unshare", "--mount", "--propagation", "private", "sh", "-c", script],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        import ray

        deadline = time.monotonic() + 120
        ray.init(address=c.address, include_dashboard=False, log_to_driver=False)
        try:
            while len([n for n in ray.nodes() if n["Alive"]]) < 4:
                if blind.poll() is not None:
                    pytest.skip(
                        f"cannot start a node in its own mount namespace: {blind.stderr.read()}"
                    )
                assert time.monotonic() < deadline, "the third node never joined"
                time.sleep(0.5)
        finally:
            ray.shutdown()
        path = campaign_file(tmp_path, stores)
        driver = taxons("campaign", path, "--backend", "ray", "--address", c.address)
        out, _ = driver.communicate(timeout=300)
        assert driver.returncode == 2, out
        assert f"{stores}: node" in out and "does not see this directory" in out
        assert not (stores / "tiny").exists()  # nothing ran
    finally:
        blind.send_signal(signal.SIGTERM)
        blind.wait(timeout=60)
