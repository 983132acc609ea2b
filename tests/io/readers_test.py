"""A store read by readers other than the one that wrote it (issue 61): the HDF5 command-line
tools (HDF5 1.10 on Debian 12) and h5py 3.11 (HDF5 1.14), each checked against what taxons
reads, on a closed store and on one a writer still holds open; and the stores of format 1
(written with ``libver="latest"``) still read, resumed and verified, keeping their format."""

import fcntl
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from taxons.core.job import parse_job
from taxons.envs.maze import HardMaze
from taxons.io.store import FORMAT_VERSION, Store, StoreLock
from taxons.io.store import writer as store_writer
from tests.conftest import TINY_JOB, run_generations, run_taxons

OLD_H5PY = "3.11.0"  # bundles HDF5 1.14.2, as many researchers' environments still have it

#: run by the old h5py: every dataset and root attribute of the archive, written to an npz
DUMP = """
import json, sys
import h5py, numpy as np
out = {}
with h5py.File(sys.argv[1], "r", swmr=sys.argv[3] == "live") as f:
    f.visititems(lambda name, obj: out.__setitem__(name, obj[()])
                 if isinstance(obj, h5py.Dataset) else None)
    attrs = {k: (v.decode() if isinstance(v, bytes) else
                 v.tolist() if hasattr(v, "tolist") else v) for k, v in f.attrs.items()}
    out["hdf5"] = np.array(h5py.version.hdf5_version)
np.savez(sys.argv[2], attrs=np.array(json.dumps(attrs)), **out)
"""


@pytest.fixture
def written(tmp_path) -> Path:
    run = run_generations(parse_job(TINY_JOB), HardMaze(steps=100), tmp_path / "run", 2)
    run.store.close()
    return run.store.path


def tool(name: str) -> str:
    path = shutil.which(name)
    if path is None:
        pytest.skip(f"{name} not installed (Debian: apt-get install hdf5-tools; .ci/run does)")
    return path


def stored(path: Path) -> dict[str, np.ndarray]:
    """What taxons's own h5py reads: every dataset, by its path in the file."""
    with Store.open(path) as store:
        return {name: store.file[name][()] for name in Store.DATASETS}


def test_new_stores_are_written_in_the_hdf5_1_10_format(written):
    with h5py.File(written / "archive.h5", "r") as f:
        assert f.attrs["format_version"] == FORMAT_VERSION == 2
    # the superblock of a SWMR file is version 3, which HDF5 1.10 introduced
    assert (written / "archive.h5").read_bytes()[8] == 3


def test_h5ls_lists_every_dataset_with_its_rows(written):
    out = subprocess.run(
        [tool("h5ls"), "-r", str(written / "archive.h5")], capture_output=True, text=True
    )
    assert out.returncode == 0, out.stderr
    assert "ERROR" not in out.stdout
    listed = dict(line.split(None, 1) for line in out.stdout.splitlines())
    for name, data in stored(written).items():
        dims = ", ".join(str(n) for n in data.shape)
        shown = listed["/" + name]
        if name == "buffer/frames":
            assert shown.strip() == f"Dataset {{{dims}}}"
        else:  # resizable: the first dimension has no bound
            first, *rest = data.shape
            assert shown.strip() == "Dataset {" + ", ".join([f"{first}/Inf", *map(str, rest)]) + "}"


def test_h5dump_dumps_each_dataset_as_taxons_reads_it(written, tmp_path):
    h5dump = tool("h5dump")
    for name, data in stored(written).items():
        raw = tmp_path / (name.replace("/", "-") + ".bin")
        out = subprocess.run(
            [h5dump, "-d", "/" + name, "-b", "LE", "-o", str(raw), str(written / "archive.h5")],
            capture_output=True,
            text=True,
        )
        assert out.returncode == 0 and "error" not in out.stderr.lower(), (name, out.stderr)
        dumped = np.fromfile(raw, dtype=data.dtype.newbyteorder("<")).reshape(data.shape)
        np.testing.assert_array_equal(dumped, data, err_msg=name)


def test_h5dump_prints_the_job_attribute(written):
    out = subprocess.run(
        [tool("h5dump"), "-a", "/job", str(written / "archive.h5")],
        capture_output=True,
        text=True,
    )
    assert out.returncode == 0, out.stderr
    with Store.open(written) as store:
        job = store.job_text
    # h5dump prints the string's lines indented under its first, between double quotes
    text = out.stdout.split('(0): "', 1)[1].rsplit('"', 1)[0]
    assert [line.strip() for line in text.rstrip().splitlines()] == [
        line.strip() for line in job.rstrip().splitlines()
    ]


@pytest.fixture(scope="session")
def old_h5py() -> Path:
    """The python of a throwaway virtual environment with h5py 3.11, made once per machine
    (under the user's cache directory, locked against parallel test processes)."""
    cache = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "taxons-tests"
    venv = cache / f"h5py-{OLD_H5PY}"
    python = venv / "bin" / "python"
    cache.mkdir(parents=True, exist_ok=True)
    with open(cache / f"h5py-{OLD_H5PY}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not (venv / ".ready").exists():
            shutil.rmtree(venv, ignore_errors=True)
            subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
            pip = subprocess.run(
                [str(python), "-m", "pip", "install", "--quiet", f"h5py=={OLD_H5PY}", "numpy<2"],
                capture_output=True,
                text=True,
                timeout=600,
            )
            if pip.returncode != 0:
                pytest.skip(f"could not install h5py {OLD_H5PY}: {pip.stderr.strip()[-300:]}")
            (venv / ".ready").touch()
    return python


def read_with(python: Path, archive: Path, out: Path, *, live: bool = False):
    done = subprocess.run(
        [str(python), "-c", DUMP, str(archive), str(out), "live" if live else "closed"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    return done


def assert_reads_as_taxons_does(python: Path, store: Store, out: Path, *, live=False) -> dict:
    """Reads ``store`` (open here, by its writer when ``live``) with the old h5py."""
    done = read_with(python, store.path / "archive.h5", out, live=live)
    assert done.returncode == 0, done.stderr
    dumped = np.load(out)
    assert str(dumped["hdf5"]).startswith("1.14")
    if live:
        # what a reader of this taxons sees (the writer's own view holds what it has not
        # flushed yet: the last generation's time_store, measured after its flush)
        ours_out = out.with_suffix(".ours.npz")
        done = read_with(Path(sys.executable), store.path / "archive.h5", ours_out, live=True)
        assert done.returncode == 0, done.stderr
        ours = {name: np.load(ours_out)[name] for name in Store.DATASETS}
        np.testing.assert_array_equal(ours["archive/params"], store.file["archive/params"][()])
    else:
        ours = {name: store.file[name][()] for name in Store.DATASETS}
    for name, data in ours.items():
        np.testing.assert_array_equal(dumped[name], data, err_msg=name)
    attrs = json.loads(str(dumped["attrs"]))
    assert attrs["job"] == store.job_text and attrs["seed"] == store.job.seed
    assert attrs["format_version"] == FORMAT_VERSION
    return ours


def test_h5py_on_hdf5_1_14_reads_every_dataset_and_attribute(old_h5py, written, tmp_path):
    with Store.open(written) as store:
        assert_reads_as_taxons_does(old_h5py, store, tmp_path / "dump.npz")


def test_h5py_on_hdf5_1_14_reads_a_store_while_its_run_writes_it(old_h5py, tmp_path):
    env = HardMaze(steps=100)
    run = run_generations(parse_job(TINY_JOB), env, tmp_path / "run", 2)
    try:
        assert not run.store.file.id.get_intent() & h5py.h5f.ACC_RDONLY  # still the writer's
        first = assert_reads_as_taxons_does(
            old_h5py, run.store, tmp_path / "a.npz", live=True
        )
        from taxons.run.pool import InProcessPool

        run.execute(InProcessPool(env), generations=3)
        later = assert_reads_as_taxons_does(
            old_h5py, run.store, tmp_path / "b.npz", live=True
        )
        assert len(later["history/generation"]) == len(first["history/generation"]) + 1
    finally:
        run.store.close()


def format_1_store(path: Path, monkeypatch, generations: int = 2) -> Path:
    """A run's store as taxons wrote them before format 2 (``libver="latest"``)."""
    with monkeypatch.context() as m:
        m.setattr(store_writer, "FORMAT_VERSION", 1)
        run = run_generations(parse_job(TINY_JOB), HardMaze(steps=100), path, generations)
        run.store.close()
    return path


def resume_to(path: Path, generations: int) -> None:
    from taxons.run.pool import InProcessPool
    from taxons.run.session import resume_run

    run = resume_run(path, generations=generations)
    run.execute(InProcessPool(HardMaze(steps=100)), generations=generations)
    run.store.close()


def assert_same_data(a: Path, b: Path) -> None:
    """The same datasets but for the timings."""
    with Store.open(a) as x, Store.open(b) as y:
        for name in Store.DATASETS:
            if not name.startswith("history/time") and name != "history/wall_time":
                np.testing.assert_array_equal(x.file[name][()], y.file[name][()], err_msg=name)


@pytest.fixture
def four_generations(tmp_path) -> Path:
    run = run_generations(parse_job(TINY_JOB), HardMaze(steps=100), tmp_path / "new", 4)
    run.store.close()
    return run.store.path


def test_a_store_of_format_1_reads_resumes_and_verifies_keeping_its_format(
    old_h5py, tmp_path, monkeypatch, four_generations
):
    from taxons.tools.verify import verify_store

    old = format_1_store(tmp_path / "old", monkeypatch)
    # the reason for format 2: HDF5 1.14 cannot read the datasets of format 1
    done = read_with(old_h5py, old / "archive.h5", tmp_path / "old.npz")
    assert done.returncode != 0 and "bad version number for layout message" in done.stderr

    resume_to(old, 4)
    with h5py.File(old / "archive.h5", "r") as f:
        assert f.attrs["format_version"] == 1
    assert_same_data(old, four_generations)
    verdict = verify_store(old)
    assert verdict.problems == [], verdict


def test_upgrade_rewrites_a_format_1_store_that_old_readers_then_read_and_that_resumes(
    old_h5py, tmp_path, monkeypatch, four_generations
):
    old = format_1_store(tmp_path / "old", monkeypatch)
    before = stored(old)
    done = run_taxons("upgrade", old)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == (
        f"{old}: format 1 rewritten as format 2, which HDF5 1.10 and later read"
    )
    assert not (old / "archive.h5.partial").exists()
    after = stored(old)
    for name in Store.DATASETS:
        np.testing.assert_array_equal(after[name], before[name], err_msg=name)
    with Store.open(old) as store:
        assert_reads_as_taxons_does(old_h5py, store, tmp_path / "dump.npz")
    assert run_taxons("verify", old).returncode == 0
    once = (old / "archive.h5").read_bytes()
    again = run_taxons("upgrade", old)
    assert again.returncode == 0 and again.stdout.strip() == (
        f"{old}: already format 2; nothing to do"
    )
    assert (old / "archive.h5").read_bytes() == once
    resume_to(old, 4)
    assert_same_data(old, four_generations)


def test_upgrade_leaves_a_damaged_or_live_store_as_it_was(tmp_path, monkeypatch):
    old = format_1_store(tmp_path / "old", monkeypatch)
    archive = old / "archive.h5"
    with h5py.File(archive, "r") as f:
        offset = f["archive/params"].id.get_chunk_info(0).byte_offset
    data = bytearray(archive.read_bytes())
    data[offset + 8] ^= 0x40
    archive.write_bytes(bytes(data))
    done = run_taxons("upgrade", old)
    assert done.returncode == 2
    assert done.stderr.startswith(f"taxons: error: {archive}: not upgraded, the store is as it")
    assert len(done.stderr.strip().splitlines()) == 1
    assert archive.read_bytes() == bytes(data) and not (old / "archive.h5.partial").exists()

    live = format_1_store(tmp_path / "live", monkeypatch)
    before = (live / "archive.h5").read_bytes()
    lock = StoreLock(live)
    lock.acquire()  # as a running run holds it
    try:
        done = run_taxons("upgrade", live)
    finally:
        lock.release()
    assert done.returncode == 2 and "in use" in done.stderr, done.stderr
    assert (live / "archive.h5").read_bytes() == before
