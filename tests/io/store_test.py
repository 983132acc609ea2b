import errno

import h5py
import numpy as np
import pytest

from taxons.core.job import parse_job
from taxons.envs.maze import HardMaze
from taxons.io.store import Store, StoreError
from tests.conftest import TINY_JOB, run_generations


@pytest.fixture
def written(tmp_path):
    job = parse_job(TINY_JOB)
    env = HardMaze(steps=100)
    return run_generations(job, env, tmp_path / "run", 2).store


def test_every_dataset_has_checksums(written):
    assert written.unchecked() == []
    for name in Store.DATASETS:
        assert written.file[name].fletcher32, name
    written.close()


def test_a_failed_flush_is_an_os_error_and_the_file_is_left_alone(written, monkeypatch):
    # h5py raises RuntimeError from File.flush on a full disk; closing then flushed again
    message = (
        "Unable to synchronously flush file (file write failed: errno = 28, "
        "error message = 'No space left on device')"
    )

    def full(*args):
        raise RuntimeError(message)

    monkeypatch.setattr(Store, "_append", full)
    with pytest.raises(OSError) as caught:
        written.append(None)
    assert caught.value.errno == errno.ENOSPC and written.broken
    flushes = []
    monkeypatch.setattr(h5py.File, "flush", lambda self: flushes.append(self))
    written.close()
    assert flushes == [] and written.file.id.valid  # neither flushed nor closed
    written.lock.acquire()  # the lock was released: another writer could take over
    written.lock.release()


def test_a_flipped_bit_fails_the_read_that_meets_it(written):
    path = written.path / "archive.h5"
    offset = written.file["archive/params"].id.get_chunk_info(0).byte_offset
    written.close()
    with open(path, "r+b") as f:
        f.seek(offset + 8)
        byte = f.read(1)
        f.seek(offset + 8)
        f.write(bytes([byte[0] ^ 0x40]))
    with Store.open(written.path) as store:
        assert store.history()["generation"].tolist() == [0, 1]  # other datasets still read
        with pytest.raises(StoreError, match="/archive/params is damaged: its checksum"):
            store.archive()
        (problem,) = store.damaged()
        assert "/archive/params rows 0-9" in problem


def test_a_damaged_one_row_chunk_is_named_as_one_row(written):
    # the buffer's frames are chunked a slot at a time: "rows 2-2" read as a range
    path = written.path / "archive.h5"
    ds = written.file["buffer/frames"]
    info = next(
        ds.id.get_chunk_info(i)
        for i in range(ds.id.get_num_chunks())
        if ds.id.get_chunk_info(i).size
    )
    row = info.chunk_offset[0]
    written.close()
    with open(path, "r+b") as f:
        f.seek(info.byte_offset + 8)
        byte = f.read(1)
        f.seek(info.byte_offset + 8)
        f.write(bytes([byte[0] ^ 0x40]))
    with Store.open(written.path) as store:
        (problem,) = store.damaged()
    assert f"/buffer/frames row {row} is damaged: " in problem, problem


def test_damage_checks_only_read(written):
    path = written.path / "archive.h5"
    written.close()
    before = path.read_bytes()
    with Store.open(written.path) as store:
        assert store.damaged() == []
        assert np.all(np.isfinite(store.archive()["params"]))
    assert path.read_bytes() == before


def test_every_dataset_says_what_it_holds(written):
    from taxons.io.store import DATASET_ATTRIBUTES

    assert set(DATASET_ATTRIBUTES) == set(Store.DATASETS)
    for name in Store.DATASETS:
        attrs = written.file[name].attrs
        assert attrs["description"] and attrs["units"], name
    written.close()


def test_the_run_s_facts_are_properties(written, tmp_path):
    job = parse_job(TINY_JOB)
    assert written.job == job and parse_job(written.job_text) == job
    assert written.identity == {
        "environment": "maze",
        "method": job.method,
        "seed": job.seed,
        "version": str(written.file.attrs["version"]),
    }
    assert written.param_count == HardMaze(steps=100).spec.param_count
    assert written.bounds.dtype == np.float64 and written.bounds.tolist() == [[0, 600], [0, 600]]
    run_id = written.run_id
    assert len(run_id) == 36 and written.run_id == run_id
    # a store from before run ids gets one derived from its seed, method and path: stable
    del written.file.attrs["run_id"]
    assert written.run_id == written.run_id != run_id
    written.close()


def test_stores_are_found_at_or_under_a_directory(tmp_path):
    from taxons.io.store import ARCHIVE_FILE, is_store, stores_under

    for run in ("c/ant/nt/seed-1", "c/ant/nt/seed-0", "c/maze/taxons/seed-0"):
        (tmp_path / run).mkdir(parents=True)
        (tmp_path / run / ARCHIVE_FILE).write_bytes(b"")  # found by name: opening checks it
    (tmp_path / "c/empty").mkdir()
    (tmp_path / "c/odd" / ARCHIVE_FILE).mkdir(parents=True)  # a directory is no archive
    assert stores_under(tmp_path / "c") == [
        tmp_path / "c/ant/nt/seed-0",
        tmp_path / "c/ant/nt/seed-1",
        tmp_path / "c/maze/taxons/seed-0",
    ]
    assert stores_under(tmp_path / "c/ant/nt/seed-0") == [tmp_path / "c/ant/nt/seed-0"]
    assert stores_under(tmp_path / "c/empty") == []
    assert is_store(tmp_path / "c/maze/taxons/seed-0") and not is_store(tmp_path / "c/odd")


def test_a_store_is_sized_by_its_schema_alone(tmp_path):
    import h5py
    import numpy as np

    from taxons.io.store import Store, StoreSchema

    schema = StoreSchema(
        param_count=7,
        descriptor_dim=3,
        population=4,
        buffer_slots=6,
        bounds=None,
        job_text='name = "x"\n',
        seed=5,
        environment="somewhere",
        method="taxons",
    )
    with Store.create(tmp_path / "s", schema=schema):
        pass
    with h5py.File(tmp_path / "s" / "archive.h5", "r") as f:
        assert f["archive/params"].shape == (0, 7) and f["archive/latents"].shape == (0, 3)
        assert f["buffer/frames"].shape == (6, 4, 64, 64, 3)
        assert np.isnan(f.attrs["bounds"]).all()  # no ground truth
        assert (f.attrs["seed"], f.attrs["environment"], f.attrs["job"]) == (
            5,
            "somewhere",
            'name = "x"\n',
        )


def _flip_on_disk(archive, old: bytes, new: bytes) -> None:
    data = archive.read_bytes()
    assert data.count(old) == 1, data.count(old)
    archive.write_bytes(data.replace(old, new))


@pytest.mark.parametrize(
    "old, new, name",
    [(b"steps = 100", b"steps = 500", "job"), (b"\x00maze\x00", b"\x00mazf\x00", "environment")],
)
def test_a_root_attribute_changed_on_disk_is_refused_and_verify_names_it(written, old, new, name):
    from taxons.tools.verify import verify_store

    path = written.path
    written.close()
    with Store.open(path) as s:
        assert s.job.environment.options["steps"] == 100
    _flip_on_disk(path / "archive.h5", old, new)
    with pytest.raises(StoreError, match=f"the attribute {name} is damaged"):
        Store.open(path)
    verdict = verify_store(path)
    assert len(verdict.problems) == 1 and f"attribute {name} is damaged" in verdict.problems[0]


def test_a_store_written_before_the_seals_is_read_with_a_note(written):
    from taxons.io.store import ATTRIBUTES_DIGEST
    from taxons.tools.verify import verify_store

    path = written.path
    written.close()
    with h5py.File(path / "archive.h5", "r+", libver="latest") as f:
        del f.attrs[ATTRIBUTES_DIGEST]  # as a store written before the seals
    with Store.open(path):
        pass
    verdict = verify_store(path)
    assert verdict.problems == [] and any("attributes" in n for n in verdict.notes)
