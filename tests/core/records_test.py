import dataclasses
import subprocess
import sys

import h5py
import numpy as np
import pytest

from taxons.core.records import HISTORY_FIELDS, GenerationHistory


def test_the_history_columns_are_the_records_fields_with_their_dtypes():
    names = [f.name for f in dataclasses.fields(GenerationHistory)]
    assert list(HISTORY_FIELDS) == names
    assert HISTORY_FIELDS["generation"] == "int32" and HISTORY_FIELDS["metric"] == "int8"
    row = GenerationHistory(
        generation=3,
        coverage=1.5,
        archive_size=20,
        metric=1,
        evaluations=400,
        ae_loss=float("nan"),
        wall_time=2.0,
        time_evaluate=1.0,
        time_autoencoder=0.5,
        time_novelty=0.1,
    )
    # what the store fills in, and the faults, default to nothing
    assert (row.time_store, row.time_checkpoint, row.faults) == (0.0, 0.0, 0)
    with pytest.raises(dataclasses.FrozenInstanceError):
        row.coverage = 2.0
    with pytest.raises(TypeError, match="coverage"):
        GenerationHistory(generation=0)  # a column left out is an error, not a silent zero


def test_the_store_writes_every_history_column_with_its_dtype(tmp_path):
    from taxons.core.job import parse_job
    from taxons.envs.maze import HardMaze
    from taxons.run.pool import InProcessPool
    from tests.conftest import TINY_JOB, make_run

    env = HardMaze(steps=100)
    with make_run(parse_job(TINY_JOB), env, tmp_path / "s") as run:
        run.execute(InProcessPool(env), generations=2)
    with h5py.File(tmp_path / "s" / "archive.h5", "r") as f:
        assert set(f["history"]) == set(HISTORY_FIELDS)
        for name, dtype in HISTORY_FIELDS.items():
            assert f[f"history/{name}"].dtype == np.dtype(dtype) and len(f[f"history/{name}"]) == 2
        assert f["history/generation"][()].tolist() == [0, 1]


def test_the_search_imports_no_storage_code():
    probe = (
        "import sys, taxons.core.search; "
        "print(sorted({'h5py', 'taxons.io.store'} & set(sys.modules)))"
    )
    done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "[]"


def test_the_archive_grows_without_copying_what_it_holds_and_a_relabel_keeps_old_views():
    from taxons.core.records import Archive

    archive = Archive(descriptor_dim=3)
    assert len(archive) == 0 and archive.latents.shape == (0, 3)
    rows = []
    for g in range(30):  # past the first capacity (64 rows) and a growth
        params = np.full((5, 4), g, np.float32)
        frames = np.full((5, 64, 64, 3), g, np.uint8)
        positions = np.full((5, 2), g, np.float32)
        latents = np.full((5, 3), g, np.float32)
        archive.append(params=params, frames=frames, positions=positions, latents=latents)
        rows.append(params)
        if g == 3:
            early = archive.params
    assert len(archive) == 150 and archive.params.dtype == np.float32
    np.testing.assert_array_equal(archive.params, np.concatenate(rows))
    np.testing.assert_array_equal(early, np.concatenate(rows[:4]))  # a view kept its rows
    before = archive.latents
    archive.relabel(np.zeros((150, 3), np.float32))
    assert before[-1, 0] == 29 and archive.latents[-1, 0] == 0
    with pytest.raises(ValueError, match="149 codes for an archive of 150"):
        archive.relabel(np.zeros((149, 3), np.float32))
    with pytest.raises(ValueError, match="unequal length"):
        archive.append(params=params, frames=frames[:2], positions=positions, latents=latents)
    again = Archive.of(
        params=archive.params, frames=archive.frames, positions=archive.positions,
        latents=archive.latents,
    )
    np.testing.assert_array_equal(again.frames, archive.frames)
