"""What a store, a checkpoint or a directory holds is input: checked whole before anything is
written, refused in one line naming the file and field (issue 59, items 4-7)."""

import io
import json

import h5py
import numpy as np
import pytest

from taxons.core.job import JobError, parse_job
from taxons.envs.maze import HardMaze
from taxons.io.store import Store, StoreError, seal_attributes
from taxons.run.session import resume_run, start_run
from taxons.run.validation import RunError, validate
from tests.conftest import ROOT, TINY_JOB, run_generations, run_taxons


def snapshot(path):
    return {
        str(p.relative_to(path)): p.read_bytes()
        for p in sorted(path.rglob("*"))
        if p.is_file() and p.name != "lock"
    }


@pytest.fixture
def stopped(tmp_path):
    """A run of 2 generations, stopped (closed)."""
    run = run_generations(parse_job(TINY_JOB), HardMaze(steps=100), tmp_path / "run", 2)
    run.close()
    return tmp_path / "run"


def _rewrite_state(store, *, meta=None, keep_digest=False, **arrays):
    """Rewrites checkpoint/state.npz as an older taxons (no digest entry) or a crafted one."""
    path = store / "checkpoint" / "state.npz"
    with np.load(path) as d:
        entries = {name: d[name] for name in d.files}
    if not keep_digest:
        entries.pop("sha256")
    if meta is not None:
        entries["meta"] = np.array(json.dumps(meta(json.loads(str(entries["meta"])))))
    entries.update(arrays)
    buf = io.BytesIO()
    np.savez(buf, **entries)
    path.write_bytes(buf.getvalue())


def _drop(key):
    def change(meta):
        del meta[key]
        return meta

    return change


def _set(key, value):
    def change(meta):
        meta[key] = value
        return meta

    return change


STATES = [
    ({"latents": np.full((10, 10), np.nan, np.float32)}, "latents are not finite"),
    ({"latents": np.zeros((10, 3), np.float32)}, "latents are 3 wide"),
    ({"latents": np.zeros((7, 10), np.float32)}, "latents has 7 rows"),
    ({"population": np.zeros((3, 42), np.float32)}, "population is (3, 42)"),
    ({"population": np.zeros((20, 42), np.float64)}, "population is float64"),
    ({"population": np.full((20, 42), np.inf, np.float32)}, "population is not finite"),
    ({"meta": _set("rng", {"mutation": {"bit_generator": "X"}})}, "rng"),
    ({"meta": _set("rng", {"evil": {}})}, "unknown stream"),
    ({"meta": _set("extra", 1)}, "extra is not a checkpoint field"),
    ({"meta": _drop("faults")}, "faults is missing"),
    ({"meta": _set("generation", "2")}, "generation is '2'"),
    ({"meta": _set("archive_size", -1)}, "below 0"),
    ({"meta": _set("elapsed", float("nan"))}, "elapsed"),
    ({"meta": _set("autoencoder_file", "../../etc/passwd")}, "not an autoencoder file name"),
    ({"meta": lambda m: [m]}, "not an object"),
]


@pytest.mark.parametrize("change, message", STATES)
def test_a_bad_checkpoint_of_any_format_is_refused_before_anything_is_written(
    stopped, change, message
):
    _rewrite_state(stopped, **change)
    before = snapshot(stopped)
    with pytest.raises(RunError) as caught:
        resume_run(stopped)
    assert message in caught.value.message and "state.npz" in caught.value.message
    assert "\n" not in caught.value.message
    assert snapshot(stopped) == before
    with Store.open(stopped) as s:  # and still readable
        assert s.generations_done == 2


def test_an_old_format_checkpoint_that_is_whole_still_resumes(stopped):
    _rewrite_state(stopped)  # without its digest entry, as before issue 16
    with resume_run(stopped) as run:
        assert run.started_at == 2


def _seal_job(store, text):
    with h5py.File(store / "archive.h5", "r+", libver="latest") as f:
        f.attrs["job"] = text
        seal_attributes(f)


def test_a_stored_module_environment_is_not_imported_unless_allowed(stopped, tmp_path):
    marker = tmp_path / "imported"
    (tmp_path / "evil_mod.py").write_text(
        f"open({str(marker)!r}, 'w').write('ran')\nclass Env:\n    pass\n"
    )
    with h5py.File(stopped / "archive.h5", "r") as f:
        text = str(f.attrs["job"])
    _seal_job(stopped, text.replace('name = "maze"', 'name = "evil_mod:Env"'))
    env = {"PYTHONPATH": f"{tmp_path}:{ROOT}", "PATH": "/usr/bin:/bin"}
    for args in (("resume", stopped), ("export", stopped, "--to", tmp_path / "out")):
        result = run_taxons(*args, env=env)
        assert result.returncode == 2, result.stderr
        assert "--allow-module evil_mod" in result.stderr, result.stderr
        assert not marker.exists(), args
    allowed = run_taxons("--allow-module", "evil_mod", "resume", stopped, env=env)
    assert marker.exists()  # imported because the user said so (and then refused: no class)
    assert allowed.returncode == 2 and "evil_mod:Env" in allowed.stderr


@pytest.mark.parametrize("name", [":", "x:", ":Y"])
def test_an_environment_name_without_both_parts_is_one_error(name):
    job = parse_job(TINY_JOB.replace('name = "maze"', f'name = "{name}"'))
    with pytest.raises(RunError, match="both parts named"):
        validate(job, "job.toml")


def test_values_read_from_files_are_bounded(tmp_path):
    from taxons.core.config import MAX_STEPS
    from taxons.run.campaign import check_campaign, load_campaign

    job = parse_job(TINY_JOB.replace("steps = 100", f"steps = {MAX_STEPS + 1}"))
    with pytest.raises(RunError, match="environment.steps"):
        validate(job, "job.toml")
    (tmp_path / "job.toml").write_text(TINY_JOB)
    campaign = tmp_path / "c.toml"
    campaign.write_text('name = "c"\njobs = ["job.toml"]\nthreads_per_run = 100000\n')
    with pytest.raises(JobError, match="threads_per_run"):
        load_campaign(campaign)
    campaign.write_text('name = "c"\njobs = ["job.toml"]\nseeds = 100000\n')
    with pytest.raises(JobError, match="seeds: 100000 is more than a campaign runs"):
        load_campaign(campaign)
    campaign.write_text(f'name = "c"\njobs = ["job.toml"]\ngenerations = {10**10}\n')
    with pytest.raises(JobError, match="memory"):
        check_campaign(load_campaign(campaign))
    for twice in ('jobs = ["job.toml", "job.toml"]', 'jobs = ["job.toml"]\nmethods = ["nt", "nt"]'):
        campaign.write_text(f'name = "c"\n{twice}\n')
        with pytest.raises(JobError, match="listed twice"):
            load_campaign(campaign)
    result = run_taxons("reproduce", tmp_path / "x.run.npz", "--threads", 100000)
    assert result.returncode == 2 and "--threads" in result.stderr


def test_start_deletes_nothing_that_is_not_a_store(tmp_path):
    job, env = parse_job(TINY_JOB), HardMaze(steps=100)
    for inside in ("checkpoint/notes.txt", "notes.txt"):
        path = tmp_path / inside.replace("/", "-")
        (path / inside).parent.mkdir(parents=True)
        (path / inside).write_text("mine")
        for force in (False, True):
            with pytest.raises(RunError, match=f"holds {inside}"):
                start_run(job, env, path, force=force)
            assert (path / inside).read_text() == "mine"
    # --force replaces a store whole: its recordings and outputs go with it
    store = tmp_path / "store"
    start_run(job, env, store).close()
    (store / "run-2.rrd").write_bytes(b"old")
    (store / "replays").mkdir()
    (store / "replays" / "replay-3.rrd").write_bytes(b"old")
    with pytest.raises(RunError, match="a store is already there"):
        start_run(job, env, store)
    start_run(job, env, store, force=True).close()
    assert not (store / "run-2.rrd").exists() and not (store / "replays").exists()
    result = run_taxons("start", ROOT / "jobs" / "maze-smoke.toml", "--store", "")
    assert result.returncode == 2 and "empty path" in result.stderr


def test_store_error_for_a_stranger_in_the_directory_is_a_store_error(tmp_path):
    from taxons.io.store import StoreSchema

    (tmp_path / "s").mkdir()
    (tmp_path / "s" / "data.csv").write_text("x")
    schema = StoreSchema(
        param_count=2,
        descriptor_dim=2,
        population=2,
        buffer_slots=2,
        bounds=None,
        job_text=TINY_JOB,
        seed=0,
        environment="maze",
        method="taxons",
    )
    with pytest.raises(StoreError, match="holds data.csv"):
        Store.create(tmp_path / "s", schema=schema)
    assert sorted(p.name for p in (tmp_path / "s").iterdir()) == ["data.csv"]
