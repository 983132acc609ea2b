"""A full disk at every moment of a run: before it starts, at resume, and in the middle of a
generation, a training and a checkpoint. Each time the run stops with one line saying how much
it needs, the store keeps every generation it had, and once space is free it resumes exactly.

Real small file systems (tmpfs, root only) and a disk filled at a chosen point by the fault
hook (``TAXONS_FAULT=fill@POINT:INDEX``), so that no verdict depends on timing."""

import subprocess
from pathlib import Path

import pytest

from taxons.io.store import Store
from tests.run.resume_test import assert_same_run, finish, reference, snapshot

pytestmark = pytest.mark.slow
__all__ = ["reference"]  # the module-scoped fixture, shared with resume_test

SMOKE_JOB = Path(__file__).parents[2] / "jobs" / "maze-smoke.toml"


@pytest.fixture
def small_disk(tmp_path):
    """A tmpfs of a size the test picks (``small_disk("40m")``), unmounted at the end."""
    mounts = []

    def mount(size: str) -> Path:
        point = tmp_path / f"disk-{len(mounts)}"
        point.mkdir()
        if subprocess.run(
            ["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(point)]
        ).returncode:
            pytest.skip("cannot mount a small tmpfs here (needs root)")
        mounts.append(point)
        return point

    yield mount
    for point in mounts:
        subprocess.run(["umount", "-l", str(point)])


def one_error(stderr: str) -> str:
    """The one error line of a failed command (the banner before it aside), no traceback."""
    assert "Traceback" not in stderr, stderr
    errors = [line for line in stderr.splitlines() if line.startswith("taxons:")]
    assert len(errors) == 1, stderr
    return errors[0]


def test_a_start_on_a_disk_too_small_writes_nothing(small_disk):
    disk = small_disk("4m")
    store = disk / "store"
    result = finish("start", SMOKE_JOB, "--store", store, "--quiet", "--workers", 1)
    line = one_error(result.stderr)
    assert result.returncode == 1
    assert "the disk is full" in line and "needs at least" in line, line
    assert list(disk.iterdir()) == []


def test_a_resume_on_a_still_full_disk_changes_nothing(reference, small_disk):
    disk = small_disk("40m")
    store = disk / "store"
    first = finish("start", SMOKE_JOB, "--store", store, "--quiet", "--workers", 1)
    assert first.returncode == 1
    line = one_error(first.stderr)
    assert "the disk is full" in line and f"taxons resume {store}" in line, line
    kept = Store.open(store)
    generations = kept.generations_done
    kept.close()
    assert 0 < generations < 12
    before = snapshot(store)
    for _ in range(2):  # twice: a refused resume must not make the next one worse
        again = finish("resume", store, "--quiet")
        assert again.returncode == 1
        line = one_error(again.stderr)
        assert "the disk is full" in line and "needs at least" in line, line
        assert snapshot(store) == before
    for command in ("status", "verify"):
        assert finish(command, store).returncode == 0
    subprocess.run(["mount", "-o", "remount,size=200m", str(disk)], check=True)
    result = finish("resume", store, "--quiet")
    assert result.returncode == 0, result.stderr
    assert_same_run(store, reference)


# the disk fills up (another program takes the last byte) at each vulnerable point: inside a
# training (the generation's write comes after it), between a generation's rows and its
# flush (the space reserved before the write is what saves it), and at the checkpoint's
# autoencoder file after a training (smoke job: trainings after generations 3, 7 and 11)
@pytest.mark.parametrize("point", ["training:1", "store-rows:6", "checkpoint:7"])
def test_a_disk_filled_mid_run_keeps_the_store_and_resumes_exactly(reference, small_disk, point):
    disk = small_disk("200m")
    store, ballast = disk / "store", disk / "ballast"
    env = {"TAXONS_FAULT": f"fill@{point}", "TAXONS_FILL": str(ballast)}
    result = finish("start", SMOKE_JOB, "--store", store, "--quiet", "--workers", 1, env=env)
    assert result.returncode == 1, result.stderr
    line = one_error(result.stderr)
    assert "the disk is full" in line or "No space left" in line, line
    assert f"taxons resume {store}" in line
    assert not list((store / "checkpoint").glob("*.tmp"))
    for command in ("status", "verify"):
        assert finish(command, store).returncode == 0, command
    refused = finish("resume", store, "--quiet")
    assert refused.returncode == 1 and "the disk is full" in one_error(refused.stderr)
    ballast.unlink()
    resumed = finish("resume", store, "--quiet")
    assert resumed.returncode == 0, resumed.stderr
    assert_same_run(store, reference)
