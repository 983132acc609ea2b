"""Disk space: the checks and reservations that keep a full disk from damaging a store."""

import errno
import os

import pytest

from taxons.core.job import parse_job
from taxons.envs.maze import HardMaze
from taxons.io import space
from taxons.io.checkpoint import atomic_write
from taxons.io.space import DiskFullError, human, require_free, reserve
from taxons.io.store import Store
from taxons.run.pool import InProcessPool
from taxons.run.validation import RunError
from tests.conftest import TINY_JOB, run_generations


def test_human_sizes():
    assert [human(n) for n in (999, 1000, 28_400_000, 3e9)] == [
        "999 B",
        "1.0 kB",
        "28.4 MB",
        "3.0 GB",
    ]


def test_require_free_names_the_path_the_free_space_and_the_need(tmp_path, monkeypatch):
    monkeypatch.setattr(space, "free_bytes", lambda path: 10_000)
    require_free(tmp_path, 10_000, "x")
    with pytest.raises(DiskFullError) as caught:
        require_free(tmp_path, 2_000_000, "the next generation")
    assert caught.value.errno == errno.ENOSPC
    assert str(caught.value) == (
        f"{tmp_path}: the disk is full: 10.0 kB free on its file system, the next generation "
        "needs at least 2.0 MB"
    )


def test_reserve_grows_the_file_and_refuses_what_the_disk_has_not(tmp_path, monkeypatch):
    path = tmp_path / "f"
    path.write_bytes(b"x" * 10)
    fd = os.open(path, os.O_RDWR)
    try:
        reserve(fd, 10, 1000, path=path, what="w")
        assert path.stat().st_size == 1010 and path.read_bytes()[:10] == b"x" * 10

        def full(*args):
            raise OSError(errno.ENOSPC, "No space left on device")

        monkeypatch.setattr(os, "posix_fallocate", full)
        with pytest.raises(DiskFullError):
            reserve(fd, 1010, 1000, path=path, what="w")

        def unsupported(*args):
            raise OSError(errno.EOPNOTSUPP, "Operation not supported")

        monkeypatch.setattr(os, "posix_fallocate", unsupported)
        reserve(fd, 1010, 1000, path=path, what="w")  # left to the free-space check
    finally:
        os.close(fd)


def test_a_refused_reservation_leaves_the_store_whole_and_open(tmp_path, monkeypatch):
    job = parse_job(TINY_JOB)
    env = HardMaze(steps=100)
    run = run_generations(job, env, tmp_path / "run", 2)
    monkeypatch.setattr(
        os, "posix_fallocate", lambda *a: (_ for _ in ()).throw(OSError(errno.ENOSPC, "full"))
    )
    with pytest.raises(RunError) as caught:
        run.execute(InProcessPool(env), generations=3)
    assert caught.value.code == 1 and not caught.value.abrupt
    assert "the disk is full" in caught.value.message and "taxons resume" in caught.value.message
    assert not run.store.broken
    run.close()  # flushed and closed as usual
    with Store.open(tmp_path / "run") as s:
        assert s.generations_done == 2


def test_a_failed_atomic_write_leaves_no_temporary(tmp_path, monkeypatch):
    target = tmp_path / "state.npz"
    target.write_bytes(b"old")

    def fail(*args):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "fsync", fail)
    with pytest.raises(OSError):
        atomic_write(target, b"new" * 1000)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["state.npz"]
    assert target.read_bytes() == b"old"
    monkeypatch.setattr(space, "free_bytes", lambda path: 100)
    with pytest.raises(DiskFullError):
        atomic_write(target, b"new" * 1000)
    assert target.read_bytes() == b"old"
