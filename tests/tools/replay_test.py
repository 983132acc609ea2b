"""Replaying a stored policy reproduces its stored final frame and position, bit for bit."""

import subprocess
import sys

import numpy as np
import pytest

from taxons.core.job import parse_job
from taxons.envs.registry import make_environment
from taxons.io.store import Store
from tests.conftest import ROOT


@pytest.mark.slow
@pytest.mark.parametrize("job", ["maze-smoke", "ant-smoke", "kuka-smoke", "reacher-smoke"])
def test_archived_policies_replay_exactly(tmp_path, job):
    if job == "reacher-smoke":
        pytest.importorskip("gymnasium")
    store_dir = tmp_path / job
    # the run evaluates in two worker processes; the replay below runs in this one
    run = subprocess.run(
        [sys.executable, "-m", "taxons.cli", "start", str(ROOT / "jobs" / f"{job}.toml")]
        + ["--store", str(store_dir), "--workers", "2", "--quiet"],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert run.returncode == 0, run.stderr
    with Store.open(store_dir) as store:
        archive = store.archive()
        spec = parse_job(str(store.file.attrs["job"]))
    env = make_environment(spec.environment.name, spec.environment.options)
    # entries from the first generation, the last, and between
    n = len(archive["params"])
    picks = np.unique(np.r_[0, n - 1, np.random.default_rng(0).choice(n, 6, replace=False)])
    outcome = env.evaluate(archive["params"][picks])
    assert np.array_equal(outcome.frames, archive["frames"][picks])
    assert np.array_equal(outcome.positions, archive["positions"][picks])
    # the archive holds distinct outcomes, so the comparison above is not between copies
    assert len(np.unique(archive["frames"][picks].reshape(len(picks), -1), axis=0)) > 1
