"""Bad input met by the commands, each one line naming it and a non-zero exit, nothing
left behind (issue 59, item 8)."""

import os

import h5py

from taxons.core.job import parse_job
from taxons.envs.maze import HardMaze
from taxons.io.store import seal_attributes
from tests.conftest import ROOT, TINY_JOB, run_generations, run_taxons


def _one_line(result):
    assert "Traceback" not in result.stderr, result.stderr
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("taxons: error:"), result.stderr
    return lines[0]


def test_an_archive_that_is_a_fifo_or_a_directory_is_one_line(tmp_path):
    fifo, folder = tmp_path / "fifo", tmp_path / "folder"
    fifo.mkdir()
    os.mkfifo(fifo / "archive.h5")
    (folder / "archive.h5").mkdir(parents=True)
    for store in (fifo, folder):
        for args in (
            ("status", store),
            ("resume", store),
            ("export", store, "--to", tmp_path / "x"),
        ):
            result = run_taxons(*args, timeout=60)  # a FIFO had blocked the open for ever
            assert result.returncode == 2
            assert "not a regular file" in _one_line(result)
    assert not (tmp_path / "x").exists()


def test_status_of_a_directory_with_an_unreadable_store_exits_1(tmp_path):
    run = run_generations(parse_job(TINY_JOB), HardMaze(steps=100), tmp_path / "runs" / "a", 1)
    run.close()
    (tmp_path / "runs" / "b").mkdir()
    (tmp_path / "runs" / "b" / "archive.h5").write_bytes(b"not hdf5")
    result = run_taxons("status", tmp_path / "runs")
    assert result.returncode == 1
    assert "runs/b" in _one_line(result) and "1 unreadable" in result.stdout
    assert run_taxons("status", tmp_path / "runs", "--json").returncode == 1


def test_export_of_a_store_whose_job_is_not_toml_is_one_line_and_leaves_nothing(tmp_path):
    run = run_generations(parse_job(TINY_JOB), HardMaze(steps=100), tmp_path / "s", 1)
    run.close()
    with h5py.File(tmp_path / "s" / "archive.h5", "r+", libver="latest") as f:
        f.attrs["job"] = "name = "
        seal_attributes(f)
    out = tmp_path / "deep" / "out"
    result = run_taxons("export", tmp_path / "s", "--to", out)
    assert result.returncode == 2 and "not valid TOML" in _one_line(result)
    assert not (tmp_path / "deep").exists()


def test_a_failed_export_removes_what_it_made(tmp_path):
    run = run_generations(parse_job(TINY_JOB), HardMaze(steps=100), tmp_path / "s", 1)
    run.close()
    out = tmp_path / "new" / "out"
    result = run_taxons("export", tmp_path / "s", "--to", out, "--indices", "999")
    assert result.returncode == 2
    _one_line(result)
    assert not (tmp_path / "new").exists()


def test_a_viewer_address_rerun_cannot_use_is_refused_before_anything_starts(tmp_path):
    store = tmp_path / "store"
    result = run_taxons(
        "start", ROOT / "jobs" / "maze-smoke.toml", "--store", store, "--viewer-address", "garbage"
    )
    assert result.returncode == 2 and "rerun+http://HOST:PORT/proxy" in result.stderr
    assert not store.exists()


def test_a_campaign_store_that_is_a_file_is_one_line(tmp_path):
    (tmp_path / "job.toml").write_text(TINY_JOB)
    (tmp_path / "here").write_text("a file")
    campaign = tmp_path / "c.toml"
    campaign.write_text(f'name = "c"\njobs = ["job.toml"]\nstore = "{tmp_path / "here"}"\n')
    result = run_taxons("campaign", campaign)
    assert result.returncode == 2
    assert "not a directory" in _one_line(result)
