"""Resume after any interruption: kills at random moments and at chosen points, signals,
locks, worker faults in a real run, and bad input that must leave a store untouched."""

import errno
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from taxons.store import Store

from .conftest import SMOKE_JOB

pytestmark = pytest.mark.slow

EXACT_ARCHIVE = ("params", "frames", "positions", "generation", "score", "metric")
EXACT_HISTORY = (
    "generation",
    "coverage",
    "archive_size",
    "metric",
    "evaluations",
    "ae_loss",
    "faults",
)


def taxons(*args, env=None, **kwargs) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "taxons.cli", *map(str, args)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, **(env or {})},
        **kwargs,
    )


def finish(*args, env=None) -> subprocess.CompletedProcess:
    proc = taxons(*args, env=env)
    out, err = proc.communicate(timeout=600)
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err)


def assert_same_run(store: Path, reference: Path) -> None:
    with h5py.File(store / "archive.h5") as a, h5py.File(reference / "archive.h5") as b:
        for name in EXACT_ARCHIVE:
            assert np.array_equal(a[f"archive/{name}"][()], b[f"archive/{name}"][()]), name
        np.testing.assert_allclose(
            a["archive/latents"][()], b["archive/latents"][()], rtol=0, atol=1e-6
        )
        for name in EXACT_HISTORY:
            assert np.array_equal(
                a[f"history/{name}"][()], b[f"history/{name}"][()], equal_nan=True
            ), name


def snapshot(path: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(path)): p.read_bytes()
        for p in sorted(path.rglob("*"))
        if p.is_file() and p.name != "lock"
    }


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    store = tmp_path_factory.mktemp("ref") / "store"
    result = finish("start", SMOKE_JOB, "--store", store, "--workers", 2, "--quiet")
    assert result.returncode == 0, result.stderr
    return store


def wait_for_generation(store: Path, generation: int, proc: subprocess.Popen) -> None:
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline:
        assert proc.poll() is None, proc.stderr.read()
        try:
            with Store.open(store) as s:
                if s.generations_done >= generation:
                    return
        except Exception:
            pass
        time.sleep(0.1)
    raise AssertionError("the run did not get there")


def test_killed_at_random_moments_resumes_exactly(reference, tmp_path):
    # TAXONS_KILL_SEED picks other moments, for running this many times by hand
    rng = random.Random(int(os.environ.get("TAXONS_KILL_SEED", "20201")))
    store = tmp_path / "store"
    args = ["start", SMOKE_JOB, "--store", store, "--quiet"]
    kills = 0
    for attempt in range(6):
        proc = taxons(*args, "--workers", rng.choice([1, 2]))
        try:
            # up to four kills at random moments (start-up takes 2-3 s), then it may finish
            proc.wait(timeout=rng.uniform(1.5, 7.0) if attempt < 4 else 600)
        except subprocess.TimeoutExpired:
            proc.send_signal(signal.SIGKILL)
            proc.wait()
            kills += 1
            if not (store / "archive.h5").exists():
                continue  # killed before the store was made: start again, as a user would
            # after a kill at any moment the store opens and holds whole generations
            with Store.open(store) as s:
                history, archive = s.history(), s.archive()
                g = len(history["generation"])
                assert history["generation"].tolist() == list(range(g))
                assert len(archive["params"]) == 5 * g
        else:
            assert proc.returncode == 0, proc.stderr.read()
            break
        args = ["resume", store, "--quiet"]
    else:
        raise AssertionError("never finished")
    assert kills >= 2  # a resumed run may finish before its kill comes
    # a plain (non-SWMR) reader opens it too: resume settled even a run killed after its end
    assert_same_run(store, reference)


@pytest.mark.parametrize(
    "point", ["store-rows:5", "store-latents:7", "checkpoint:3", "checkpoint:7", "training:1"]
)
def test_killed_at_a_chosen_point_resumes_exactly(reference, tmp_path, point):
    store = tmp_path / "store"
    killed = finish(
        "start", SMOKE_JOB, "--store", store, "--quiet", "--workers", 2, env={"TAXONS_FAULT": point}
    )
    assert killed.returncode == -signal.SIGKILL
    with h5py.File(store / "archive.h5", "r", libver="latest", swmr=True) as f:
        assert f["history/generation"].shape[0] <= 12
    result = finish("resume", store, "--quiet", "--workers", 1)
    assert result.returncode == 0, result.stderr
    assert_same_run(store, reference)
    # after a clean finish a plain h5py open works too
    with h5py.File(store / "archive.h5", "r") as f:
        assert f["history/generation"].shape == (12,)


@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_signals_stop_at_a_safe_point(reference, tmp_path, sig, code):
    store = tmp_path / "store"
    proc = taxons("start", SMOKE_JOB, "--store", store, "--quiet", "--workers", 2)
    wait_for_generation(store, 2, proc)
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=300)
    assert proc.returncode == code, err
    assert f"taxons resume {store}" in err
    with Store.open(store) as s:
        stopped = s.generations_done
    assert 2 <= stopped < 12
    result = finish("resume", store, "--quiet")
    assert result.returncode == 0, result.stderr
    assert_same_run(store, reference)


def test_resume_works_beside_an_open_reader(reference, tmp_path):
    # a live reader (swmr=True, as docs/store.md shows) holds HDF5's shared file lock for as
    # long as it has the file open; resuming (the writer) must not need HDF5's exclusive one
    store = tmp_path / "store"
    proc = taxons("start", SMOKE_JOB, "--store", store, "--quiet", "--workers", 1)
    wait_for_generation(store, 3, proc)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    reader = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import h5py, sys, time\n"
            f"f = h5py.File({str(store / 'archive.h5')!r}, 'r', libver='latest', swmr=True)\n"
            "print(f['history/generation'].shape[0], flush=True)\n"
            "sys.stdin.read()\n"
            "f['history/generation'].refresh()\n"
            "print(f['history/generation'].shape[0], flush=True)\n",
        ],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert int(reader.stdout.readline()) >= 3
        result = finish("resume", store, "--quiet", "--workers", 1)
        assert result.returncode == 0, result.stderr
        out, _ = reader.communicate("", timeout=60)
        assert int(out.strip()) == 12  # and the reader sees the resumed run's rows
    finally:
        reader.kill()
    assert_same_run(store, reference)


def test_resume_extends_a_finished_run(reference, tmp_path):
    store = tmp_path / "store"
    assert (
        finish("start", SMOKE_JOB, "--store", store, "--quiet", "--generations", 6).returncode == 0
    )
    again = finish("resume", store, "--quiet")
    assert again.returncode == 0 and "complete" in again.stdout
    with h5py.File(store / "archive.h5", "r") as f:  # a plain reader still opens it
        assert f["history/generation"].shape == (6,)
    result = finish("resume", store, "--quiet", "--generations", 12)
    assert result.returncode == 0, result.stderr
    assert_same_run(store, reference)
    fewer = finish("resume", store, "--generations", 3)
    assert fewer.returncode == 2 and "already has 12" in fewer.stderr


def test_a_live_store_is_refused_and_a_stale_lock_is_not(reference, tmp_path):
    store = tmp_path / "store"
    proc = taxons("start", SMOKE_JOB, "--store", store, "--quiet", "--workers", 1)
    wait_for_generation(store, 1, proc)
    for args in (["resume", store], ["start", SMOKE_JOB, "--store", store, "--force"]):
        refused = finish(*args)
        assert refused.returncode == 2 and "in use by a running taxons" in refused.stderr
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert (store / "lock").exists()
    result = finish("resume", store, "--quiet")
    assert result.returncode == 0, result.stderr
    assert_same_run(store, reference)


def test_worker_faults_are_counted_and_change_nothing(reference, tmp_path):
    marker = tmp_path / "kill-marker"
    marker.touch()
    job = tmp_path / "job.toml"
    job.write_text(
        SMOKE_JOB.read_text().replace(
            'name = "maze"\nsteps = 400',
            f'name = "tests.fault_env:KillOnce"\nsteps = 400\nmarker = "{marker}"',
        )
    )
    store = tmp_path / "store"
    result = finish("start", job, "--store", store, "--quiet", "--workers", 2)
    assert result.returncode == 0, result.stderr
    with h5py.File(store / "archive.h5") as a, h5py.File(reference / "archive.h5") as b:
        assert a["history/faults"][()].sum() == 1
        for name in EXACT_ARCHIVE:
            assert np.array_equal(a[f"archive/{name}"][()], b[f"archive/{name}"][()]), name


# -- bad input: one clear line, non-zero exit, the store untouched --------------------------


@pytest.fixture
def finished(reference, tmp_path) -> Path:
    store = tmp_path / "store"
    assert (
        finish("start", SMOKE_JOB, "--store", store, "--quiet", "--generations", 4).returncode == 0
    )
    return store


def corrupt_superblock(store: Path) -> None:
    with open(store / "archive.h5", "r+b") as f:
        f.write(b"\0" * 64)


def truncate(store: Path) -> None:
    path = store / "archive.h5"
    os.truncate(path, path.stat().st_size // 2)


def set_version(store: Path) -> None:
    with h5py.File(store / "archive.h5", "r+") as f:
        f.attrs["format_version"] = 99


def drop_dataset(store: Path) -> None:
    with h5py.File(store / "archive.h5", "r+") as f:
        del f["archive/latents"]


def drop_checkpoint(store: Path) -> None:
    (store / "checkpoint" / "state.npz").unlink()


def damage_checkpoint(store: Path) -> None:
    (store / "checkpoint" / "state.npz").write_bytes(b"garbage")


@pytest.mark.parametrize(
    "damage, message",
    [
        (corrupt_superblock, "cannot be opened as HDF5"),
        (truncate, "cannot be opened as HDF5"),
        (set_version, "format version 99"),
        (drop_dataset, "missing dataset /archive/latents"),
        (drop_checkpoint, "no checkpoint"),
        (damage_checkpoint, "unreadable checkpoint"),
    ],
)
def test_damaged_stores_are_refused_untouched(finished, damage, message):
    damage(finished)
    before = snapshot(finished)
    for args in (["resume", finished, "--generations", 8], ["status", finished]):
        if args[0] == "status" and "checkpoint" in damage.__name__:
            continue
        result = finish(*args)
        assert result.returncode == 2, result.stderr
        lines = result.stderr.strip().splitlines()
        assert len(lines) == 1 and message in lines[0] and lines[0].startswith("taxons: error:")
    assert snapshot(finished) == before


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda p: None, "no such store"),
        (lambda p: p.mkdir(), "not a store"),
        (lambda p: p.write_text("x"), "not a directory"),
    ],
)
def test_missing_or_wrong_paths(tmp_path, make, message):
    path = tmp_path / "s"
    make(path)
    result = finish("resume", path)
    assert result.returncode == 2 and message in result.stderr


def test_read_only_store_is_refused(finished):
    before = snapshot(finished)
    mode = finished.stat().st_mode
    finished.chmod(0o555)
    try:
        result = finish("resume", finished, "--generations", 8)
    finally:
        finished.chmod(mode)
    assert result.returncode == 2 and "read-only" in result.stderr
    assert snapshot(finished) == before


def test_disk_full_mid_run_keeps_what_was_written(reference, tmp_path):
    mount = tmp_path / "small"
    mount.mkdir()
    # a file system too small for the whole run: it fills up in the middle
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=12m", "tmpfs", str(mount)]).returncode:
        pytest.skip("cannot mount a small tmpfs here (needs root)")
    try:
        store = mount / "store"
        full = finish("start", SMOKE_JOB, "--store", store, "--quiet", "--workers", 1)
        assert full.returncode == 1, full.stderr
        assert (
            "No space left on device" in full.stderr or errno.errorcode[errno.ENOSPC] in full.stderr
        )
        assert "taxons resume" in full.stderr
        with Store.open(store) as s:
            kept = s.generations_done
            assert s.history()["generation"].tolist() == list(range(kept))
        assert kept < 12
        moved = tmp_path / "store"
        subprocess.run(["cp", "-a", str(store), str(moved)], check=True)
    finally:
        subprocess.run(["umount", str(mount)])
    (moved / "lock").unlink(missing_ok=True)
    result = finish("resume", moved, "--quiet")
    assert result.returncode == 0, result.stderr
    assert_same_run(moved, reference)


def check_whole_generations(s: Store) -> int:
    history, archive = s.history(), s.archive()
    g = len(history["generation"])
    assert all(len(v) == g for v in history.values())
    assert history["generation"].tolist() == list(range(g))
    assert history["archive_size"].tolist() == [5 * (i + 1) for i in range(g)]
    assert archive["generation"].tolist() == np.repeat(np.arange(g), 5).tolist()
    if g:
        assert (archive["frames"].max(axis=(1, 2, 3)) > 0).all()
    assert s.summary()["generation"] == g
    return g


def test_a_reader_sees_whole_generations_only(tmp_path):
    store = tmp_path / "store"
    proc = taxons("start", SMOKE_JOB, "--store", store, "--quiet", "--workers", 2)
    reads, held, seen = 0, None, []
    while proc.poll() is None:
        try:
            s = Store.open(store)
        except Exception:
            time.sleep(0.02)
            continue
        with s:  # a reader that opens anew each time
            check_whole_generations(s)
            reads += 1
        if held is None:
            try:
                held = Store.open(store)
            except Exception:
                continue
        held.refresh()  # and one that stays open and moves on
        seen.append(check_whole_generations(held))
    if held is not None:
        held.close()
    assert proc.returncode == 0, proc.stderr.read()
    assert reads >= 10
    assert seen == sorted(seen) and len(set(seen)) >= 3


@pytest.mark.parametrize("method", ["rs"])
def test_every_method_resumes_exactly(tmp_path, method):
    # rs draws from the generator of random policies and descriptors (as rns does); the
    # methods that train resume as taxons does, tested above
    reference = tmp_path / "reference"
    common = ["--method", method, "--quiet", "--workers", 2]
    assert finish("start", SMOKE_JOB, "--store", reference, *common).returncode == 0
    store = tmp_path / "store"
    first = finish("start", SMOKE_JOB, "--store", store, *common, "--generations", 5)
    assert first.returncode == 0, first.stderr
    result = finish("resume", store, "--quiet", "--generations", 12)
    assert result.returncode == 0, result.stderr
    assert_same_run(store, reference)
