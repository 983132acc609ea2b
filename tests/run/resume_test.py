"""Resume after any interruption: kills at random moments and at chosen points, signals,
locks, worker faults in a real run, and bad input that must leave a store untouched."""

import os
import random
import shutil
import signal
import subprocess
import sys
import time
from importlib import metadata
from pathlib import Path

import h5py
import numpy as np
import pytest

from taxons.io.store import Store
from tests.conftest import SMOKE_JOB, wait_for_generation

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


def rrd_verifies(path: Path) -> bool:
    rerun = Path(sys.executable).parent / "rerun"
    return subprocess.run([rerun, "rrd", "verify", path], capture_output=True).returncode == 0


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
    # the kill left the recording without its footer, which `rrd verify` rejects
    assert not rrd_verifies(store / "run.rrd")
    result = finish("resume", store, "--quiet", "--workers", 1)
    assert result.returncode == 0, result.stderr
    assert_same_run(store, reference)
    # resume finalised it, and the files still make one recording
    recordings = sorted(store.glob("run*.rrd"))
    assert [p.name for p in recordings] == ["run-2.rrd", "run.rrd"]
    assert all(rrd_verifies(p) for p in recordings)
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
    # one record of what it ran on per session that wrote: the start, then the extension
    with Store.open(store) as s:
        sessions = s.provenance
    assert [r["generation"] for r in sessions] == [0, 6]
    assert sessions[0]["torch"] == sessions[1]["torch"] == metadata.version("torch")
    fewer = finish("resume", store, "--generations", 3)
    assert fewer.returncode == 2 and "already has 12" in fewer.stderr


def test_a_live_store_is_refused_and_a_stale_lock_is_not(reference, tmp_path):
    store = tmp_path / "store"
    proc = taxons("start", SMOKE_JOB, "--store", store, "--quiet", "--workers", 1)
    wait_for_generation(store, 1, proc)
    # stopped, it holds its lock until killed, however fast the machine would have finished
    # the smoke job's 12 generations (6 s on an idle one: the check once came after the end)
    proc.send_signal(signal.SIGSTOP)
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


@pytest.fixture(scope="module")
def finished_once(tmp_path_factory) -> Path:
    store = tmp_path_factory.mktemp("finished") / "store"
    assert (
        finish("start", SMOKE_JOB, "--store", store, "--quiet", "--generations", 4).returncode == 0
    )
    return store


@pytest.fixture
def finished(finished_once, tmp_path) -> Path:
    """A finished 4-generation store of the test's own (a copy: tests damage it)."""
    store = tmp_path / "store"
    shutil.copytree(finished_once, store)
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


def truncate_checkpoint(store: Path) -> None:
    path = store / "checkpoint" / "state.npz"
    os.truncate(path, path.stat().st_size // 2)


def flip(path: Path, offset: int, count: int = 1, mask: int = 0xFF) -> None:
    with open(path, "r+b") as f:
        f.seek(offset)
        data = bytes(b ^ mask for b in f.read(count))
        f.seek(offset)
        f.write(data)


def damage_header(store: Path) -> None:
    # bytes inside /archive/params's object header, whose checksum HDF5 checks
    with h5py.File(store / "archive.h5", "r") as f:
        address = h5py.h5o.get_info(f["archive/params"].id).addr
    flip(store / "archive.h5", address + 20, 4)


@pytest.mark.parametrize(
    "damage, message",
    [
        (corrupt_superblock, "cannot be opened as HDF5"),
        (truncate_checkpoint, "unreadable checkpoint"),
        (damage_header, "/archive/params is damaged"),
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


def flip_chunk(store: Path, dataset: str, count: int, mask: int) -> None:
    with h5py.File(store / "archive.h5", "r") as f:
        offset = f[dataset].id.get_chunk_info(0).byte_offset
    flip(store / "archive.h5", offset + 64, count, mask)


@pytest.mark.parametrize(
    "dataset, count, mask, exported",
    # one bit of a parameter (it became -1.4e38 and passed everything); 64 bytes of frames.
    # Not 0xFF on frames: Fletcher-32 sums 16-bit words modulo 65535, where 0xFFFF and 0 are
    # the same, so white pixels flipped to black pass it (docs/store.md)
    [("archive/params", 1, 0x40, False), ("buffer/frames", 64, 0x40, True)],
)
def test_silent_corruption_is_caught(finished, tmp_path, dataset, count, mask, exported):
    flip_chunk(finished, dataset, count, mask)
    before = snapshot(finished)
    checked = finish("verify", finished)
    assert checked.returncode == 1, checked.stderr
    (line,) = checked.stderr.strip().splitlines()
    # the buffer is chunked a slot at a time: its damage is one row's ("row 0 is")
    where = f"/{dataset} row 0 is damaged" if dataset == "buffer/frames" else f"/{dataset} rows "
    assert line.startswith("taxons: problem:") and where in line
    assert "checksum does not match" in line
    export = finish("export", finished, "--to", tmp_path / "out")
    assert (export.returncode == 0) == exported, export.stderr
    if not exported:
        (line,) = export.stderr.strip().splitlines()
        assert f"/{dataset} is damaged" in line
    resumed = finish("resume", finished, "--generations", 8, "--quiet")
    assert resumed.returncode == 2, resumed.stderr
    (line,) = resumed.stderr.strip().splitlines()
    assert where in line and "taxons verify" in line
    assert snapshot(finished) == before


def test_verify_passes_a_whole_store_and_names_impossible_values(finished):
    good = finish("verify", finished, "--replay", 3)
    assert good.returncode == 0, good.stderr
    assert "ok: 4 generations, 20 archived policies" in good.stdout
    assert "3 policies replayed exactly" in good.stdout
    with h5py.File(finished / "archive.h5", "r+") as f:
        f["archive/params"][7, 0] = -1.4e38  # written through HDF5: its checksum is right
        f["archive/latents"][2, 0] += 1.0
    bad = finish("verify", finished)
    assert bad.returncode == 1
    lines = bad.stderr.strip().splitlines()
    assert len(lines) == 2 and all(line.startswith("taxons: problem:") for line in lines)
    assert "1 archived policies have parameters outside [-5, 5] (rows 7)" in lines[0]
    assert "the checkpoint's latent codes differ from the archive's" in lines[1]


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


@pytest.mark.parametrize("damaged", ["autoencoder", "state"])
def test_a_flipped_byte_in_a_checkpoint_file_is_named_by_every_reader(reference, tmp_path, damaged):
    store = tmp_path / "store"
    shutil.copytree(reference, store)
    checkpoint = store / "checkpoint"
    path = (
        next(checkpoint.glob("autoencoder-*.pt"))
        if damaged == "autoencoder"
        else (checkpoint / "state.npz")
    )
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0x01
    path.write_bytes(bytes(data))
    before = (store / "archive.h5").read_bytes()
    for args, code in (
        (["resume", store, "--generations", 14, "--quiet"], 2),
        (["status", store], 1),
        (["verify", store], 1),
        (["reach", store, "--goal-position", 100, 500], 2),
    ):
        result = finish(*args)
        assert result.returncode == code, (args, result.stderr)
        lines = [line for line in result.stderr.splitlines() if str(path) in line]
        assert len(lines) == 1 and "Traceback" not in result.stderr, (args, result.stderr)
    assert (store / "archive.h5").read_bytes() == before
    assert not (store / "reach").exists()
