import csv
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from taxons.core.job import JobError
from taxons.io.digest import DigestError, load_digests
from taxons.io.store import LOCK_FILE, Store
from taxons.run.campaign import load_campaign
from tests.conftest import ROOT, TINY_JOB, run_taxons, wait_for_generation
from tests.run.resume_test import assert_same_run

# campaign runs get cores // parallel torch threads (here 1), and the autoencoder's float sums
# depend on the thread count: reference runs below use the same
ONE_THREAD = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def taxons(*args, **kwargs):
    return run_taxons(*args, timeout=600, **kwargs)


@pytest.fixture
def tiny(tmp_path):
    (tmp_path / "tiny.toml").write_text(TINY_JOB)
    campaign = tmp_path / "campaign.toml"
    campaign.write_text(
        'name = "c"\njobs = ["tiny.toml"]\nmethods = ["taxons", "rs"]\nseeds = 2\n'
        f'parallel = 2\nstore = "{tmp_path / "runs"}"\n'
    )
    return campaign


def test_plan_is_seed_major_with_one_store_per_run(tiny, tmp_path):
    plan = load_campaign(tiny)
    assert [(r.seed, r.method) for r in plan.runs] == [
        (0, "taxons"),
        (0, "rs"),
        (1, "taxons"),
        (1, "rs"),
    ]
    assert plan.runs[3].store == tmp_path / "runs" / "tiny" / "rs" / "seed-1"
    assert all(r.generations == 4 for r in plan.runs)
    assert len(load_campaign(tiny, seeds=5, generations=9).runs) == 10


def test_parallel_overrides_how_many_run_at_once_not_the_runs(tiny):
    plan, one = load_campaign(tiny), load_campaign(tiny, parallel=1)
    assert one.parallel == 1 and one.runs == plan.runs
    with pytest.raises(JobError, match="parallel: must be at least 0"):
        load_campaign(tiny, parallel=-1)
    refused = taxons("campaign", tiny, "--parallel", 0)
    assert refused.returncode == 2 and "--parallel" in refused.stderr


def test_workers_per_run_overrides_each_runs_evaluators_not_the_runs(tiny):
    from taxons.run.scheduler import run_spec

    plan, two = load_campaign(tiny), load_campaign(tiny, workers_per_run=2)
    assert plan.workers_per_run == 1 and two.workers_per_run == 2 and two.runs == plan.runs
    assert run_spec(two, two.runs[0])["workers"] == 2
    # the file's parallel = 0 means cores // workers_per_run, so the runs at once follow it
    tiny.write_text(tiny.read_text().replace("parallel = 2", "parallel = 0"))
    cores = os.cpu_count() or 1
    assert load_campaign(tiny, workers_per_run=cores).parallel == 1
    with pytest.raises(JobError, match="workers_per_run: must be at least 1"):
        load_campaign(tiny, workers_per_run=0)
    refused = taxons("campaign", tiny, "--workers-per-run", 0)
    assert refused.returncode == 2 and "--workers-per-run" in refused.stderr
    assert not (tiny.parent / "runs").exists()


@pytest.mark.slow
def test_a_run_on_more_workers_than_the_file_says_is_the_same_run(tiny, tmp_path):
    result = taxons("campaign", tiny, "--method", "taxons", "--seed", 0, "--workers-per-run", 2)
    assert result.returncode == 0, result.stderr
    straight = tmp_path / "straight"
    args = ["start", tmp_path / "tiny.toml", "--store", straight, "--quiet", "--workers", 1]
    assert taxons(*args, env=ONE_THREAD).returncode == 0
    assert_same_run(tmp_path / "runs" / "tiny" / "taxons" / "seed-0", straight)


def test_part_of_a_campaign_keeps_the_whole_plans_runs_and_order(tiny, tmp_path):
    other = TINY_JOB.replace('name = "tiny"', 'name = "other"')
    (tmp_path / "other.toml").write_text(other)
    tiny.write_text(
        tiny.read_text().replace('jobs = ["tiny.toml"]', 'jobs = ["tiny.toml", "other.toml"]')
    )
    whole = load_campaign(tiny).runs
    part = load_campaign(tiny, only_jobs=["other"]).runs
    assert [r for r in whole if r.job_name == "other"] == list(part)
    assert [(r.seed, r.method) for r in part] == [
        (0, "taxons"),
        (0, "rs"),
        (1, "taxons"),
        (1, "rs"),
    ]
    rs_only = load_campaign(tiny, only_jobs=["tiny"], only_methods=["rs"]).runs
    assert [(r.job_name, r.method, r.seed) for r in rs_only] == [
        ("tiny", "rs", 0),
        ("tiny", "rs", 1),
    ]
    assert rs_only[1].store == tmp_path / "runs" / "tiny" / "rs" / "seed-1"
    seed_1 = load_campaign(tiny, only_seeds=[1], only_methods=["taxons"]).runs
    assert [(r.job_name, r.method, r.seed) for r in seed_1] == [
        ("tiny", "taxons", 1),
        ("other", "taxons", 1),
    ]


@pytest.mark.parametrize(
    "option, value, message",
    [
        ("--job", "tinny", "no job 'tinny' in this campaign (it has: tiny)"),
        ("--method", "ns", "no method 'ns' in this campaign (it has: taxons, rs)"),
        ("--seed", "2", "no seed 2 in this campaign (it has: 0, 1)"),
    ],
)
def test_a_part_the_campaign_does_not_hold_is_named_and_writes_nothing(
    tiny, tmp_path, option, value, message
):
    result = taxons("campaign", tiny, option, value)
    assert result.returncode == 2 and message in result.stderr
    assert result.stderr.count("\n") == 1
    assert not (tmp_path / "runs").exists()


def test_runs_carry_their_device_and_resume_once_their_store_exists(tiny, tmp_path):
    gpu = TINY_JOB.replace('name = "tiny"', 'name = "gpu"')
    (tmp_path / "gpu.toml").write_text(
        gpu.replace("[autoencoder]", '[autoencoder]\ndevice = "cuda"')
    )
    tiny.write_text(
        tiny.read_text().replace('jobs = ["tiny.toml"]', 'jobs = ["tiny.toml", "gpu.toml"]')
    )
    plan = load_campaign(tiny)
    # the Ray scheduler asks for a GPU from the job read with the campaign, not a second read
    assert {(r.job_name, r.wants_gpu) for r in plan.runs} == {("tiny", False), ("gpu", True)}
    run = plan.runs[0]
    assert not run.resumes
    run.store.mkdir(parents=True)
    (run.store / "archive.h5").write_bytes(b"")
    assert run.resumes


def _digest(directory: Path, job_text: str, *, method: str, seed: int, generations: int) -> Path:
    """A run digest of ``job_text`` run as ``method`` and ``seed`` for ``generations``, as a
    report writes it (its numbers are made up: only the run's identity and job matter here)."""
    from taxons.core.job import parse_job
    from taxons.io.digest import RunResult, save_digest

    job = parse_job(job_text).with_overrides(method=method, seed=seed, generations=generations)
    run = RunResult(
        store=directory,
        group=job.name,
        environment=job.environment.name,
        method=method,
        seed=seed,
        archive_size=np.arange(1, generations + 1) * 5,
        coverage=np.linspace(0.01, 0.1, generations),
        positions=np.zeros((5 * generations, 2), np.float32),
        archive_generation=np.repeat(np.arange(generations, dtype=np.int32), 5),
        bounds=np.array([[0.0, 600.0], [0.0, 600.0]]),
        grid=50,
        job_toml=job.to_toml(),
    )
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / run.digest_name
    save_digest(run, path)
    return path


def test_kept_digests_of_whole_runs_count_as_finished(tiny, tmp_path):
    kept = tmp_path / "results" / "runs"
    _digest(kept, TINY_JOB, method="taxons", seed=0, generations=4)
    _digest(kept, TINY_JOB, method="taxons", seed=1, generations=9)  # a longer budget holds 4
    _digest(kept, TINY_JOB, method="rs", seed=1, generations=3)  # short: it still runs
    other = TINY_JOB.replace('name = "tiny"', 'name = "other"')
    _digest(kept, other, method="rs", seed=0, generations=4)  # not this campaign's: left out
    digests = load_digests([kept])
    plan = load_campaign(tiny, kept=digests)
    assert sorted(r.label for r in plan.kept) == ["tiny taxons seed 0", "tiny taxons seed 1"]
    assert plan.runs == load_campaign(tiny).runs  # the plan is the whole campaign's
    one = load_campaign(tiny, kept=load_digests([kept / "tiny-taxons-seed-0.run.npz"]))
    assert [r.label for r in one.kept] == ["tiny taxons seed 0"]
    assert not load_campaign(tiny, kept=digests, only_seeds=[1], only_methods=["rs"]).kept


def test_a_kept_digest_that_spells_out_a_default_still_matches(tiny, tmp_path):
    kept = tmp_path / "runs"
    _digest(kept, TINY_JOB + "draw_radius = 40.0\n", method="rs", seed=0, generations=4)
    kept_runs = load_campaign(tiny, kept=load_digests([kept])).kept
    assert [r.label for r in kept_runs] == ["tiny rs seed 0"]


def test_a_key_only_ns_reads_does_not_make_the_other_methods_runs_another_job(tmp_path):
    # a job file that later clips ns's descriptor still stands for its taxons runs, not its ns
    clipped = TINY_JOB.replace(
        "population = 20", 'population = 20\nposition_descriptor = "clipped"'
    )
    (tmp_path / "tiny.toml").write_text(clipped)
    campaign = tmp_path / "campaign.toml"
    campaign.write_text('name = "c"\njobs = ["tiny.toml"]\nmethods = ["taxons", "ns"]\nseeds = 1\n')
    kept = tmp_path / "kept"
    _digest(kept, TINY_JOB, method="taxons", seed=0, generations=4)
    plan = load_campaign(campaign, kept=load_digests([kept]))
    assert [r.label for r in plan.kept] == ["tiny taxons seed 0"]
    _digest(kept, TINY_JOB, method="ns", seed=0, generations=4)
    message = "tiny ns seed 0 (search.position_descriptor: 'raw' there, 'clipped' in"
    with pytest.raises(JobError, match=re.escape(message)):
        load_campaign(campaign, kept=load_digests([kept]))


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda d: d.mkdir(), "no run digest (*.run.npz) under it"),
        (lambda d: None, "no such run digest or directory"),
        (
            lambda d: _digest(
                d, TINY_JOB.replace("epochs = 1", "epochs = 2"), method="rs", seed=1, generations=4
            ),
            "ran another job than the campaign's tiny rs seed 1 (autoencoder.epochs: 2 there, 1 in",
        ),
        (
            lambda d: (d.mkdir(), (d / "x.run.npz").write_bytes(b"not a digest")),
            "not a readable run digest",
        ),
    ],
)
def test_bad_kept_digests_are_named_and_run_nothing(tiny, tmp_path, make, message):
    kept = tmp_path / "kept"
    make(kept)
    with pytest.raises((JobError, DigestError), match=re.escape(message)):
        load_campaign(tiny, kept=load_digests([kept]))
    result = taxons("campaign", tiny, "--kept", kept)
    assert result.returncode == 2 and message in result.stderr
    assert result.stderr.count("\n") == 1
    assert not (tmp_path / "runs").exists()


def test_a_campaign_whose_runs_are_all_kept_runs_nothing(tiny, tmp_path):
    kept = tmp_path / "kept"
    for seed in (0, 1):
        for method in ("taxons", "rs"):
            _digest(kept, TINY_JOB, method=method, seed=seed, generations=4)
    result = taxons("campaign", tiny, "--kept", kept)
    assert result.returncode == 0, result.stderr
    assert "4 runs, 4 finished (4 kept as run digests), 0 to run" in result.stderr
    assert not list((tmp_path / "runs").rglob("archive.h5"))


@pytest.mark.parametrize(
    "text, message",
    [
        ('name = "c"\njobs = ["tiny.toml"]\ncolour = 1\n', "colour: unknown key"),
        (
            'name = "c"\nmethod = "ns"\n[search]\npopulation = 20\n',
            "this is a job file, not a campaign",
        ),
        ('name = "c"\njobs = ["tiny.toml"]\nmethods = ["map-elites"]\n', "unknown method"),
        ('name = "c"\njobs = ["tiny.toml"]\nseeds = [1, 1]\n', "seeds"),
        ('name = "c"\njobs = ["nowhere.toml"]\n', "nowhere.toml"),
        ('name = "c"\njobs = "tiny.toml"\n', "jobs"),
        ('jobs = ["tiny.toml"]\n', "name"),
        ("name = ", "not valid TOML"),
    ],
)
def test_bad_campaign_files_are_named_and_write_nothing(tiny, tmp_path, text, message):
    bad = tmp_path / "bad.toml"
    bad.write_text(text)
    with pytest.raises(JobError, match=message):
        load_campaign(bad)
    result = taxons("campaign", bad)
    assert result.returncode == 2 and message.split(":")[0] in result.stderr
    assert result.stderr.count("\n") == 1
    assert not (tmp_path / "runs").exists() and not (tmp_path / "store").exists()


@pytest.mark.slow
def test_campaign_runs_skips_and_extends(tiny, tmp_path):
    first = taxons("campaign", tiny, "--generations", 2)
    assert first.returncode == 0, first.stderr
    again = taxons("campaign", tiny, "--generations", 2)
    assert "4 finished, 0 to run" in again.stderr
    # at the file's budget the same stores are extended, and equal runs made at once
    full = taxons("campaign", tiny)
    assert full.returncode == 0, full.stderr
    for run in load_campaign(tiny).runs:
        with Store.open(run.store) as s:
            assert s.summary()["generation"] == 4
            assert s.file.attrs["method"] == run.method and s.file.attrs["seed"] == run.seed
        # each run's log has its progress as lines (the extension's session: generations 3-4)
        log = (run.store.parents[2] / "logs" / f"tiny-{run.method}-seed-{run.seed}.log").read_text()
        assert "generation 4 of 4: " in log and "\r" not in log
    straight = tmp_path / "straight"
    result = taxons(
        "start",
        tmp_path / "tiny.toml",
        "--store",
        straight,
        "--method",
        "taxons",
        "--seed",
        1,
        "--quiet",
        "--workers",
        1,
        env=ONE_THREAD,
    )
    assert result.returncode == 0, result.stderr
    assert_same_run(tmp_path / "runs" / "tiny" / "taxons" / "seed-1", straight)


@pytest.mark.slow
def test_stopped_campaign_resumes_where_it_stopped(tiny, tmp_path):
    proc = subprocess.Popen(
        [sys.executable, "-m", "taxons.cli", "campaign", str(tiny), "--method", "taxons"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    first = tmp_path / "runs" / "tiny" / "taxons" / "seed-0"
    deadline = time.time() + 120
    while time.time() < deadline:
        try:
            with Store.open(first) as s:
                if s.summary()["generation"] >= 1:
                    break
        except Exception:
            pass
        time.sleep(0.05)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 143, err
    assert f"continue with: taxons campaign {tiny} --method taxons\n" in err
    result = taxons("campaign", tiny, "--method", "taxons")
    assert result.returncode == 0, result.stderr
    assert "campaign 'c': 2 runs, " in result.stderr
    assert not (tmp_path / "runs" / "tiny" / "rs").exists()
    rest = taxons("campaign", tiny)
    assert rest.returncode == 0 and "4 runs, 2 finished, 2 to run" in rest.stderr
    straight = tmp_path / "straight"
    assert (
        taxons(
            "start",
            tmp_path / "tiny.toml",
            "--store",
            straight,
            "--quiet",
            "--workers",
            1,
            env=ONE_THREAD,
        ).returncode
        == 0
    )
    assert_same_run(first, straight)


@pytest.mark.slow
def test_a_killed_driver_takes_its_runs_down_and_a_new_one_completes_the_campaign(tiny, tmp_path):
    driver = subprocess.Popen(
        [sys.executable, "-m", "taxons.cli", "campaign", str(tiny), "--method", "taxons"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    first = tmp_path / "runs" / "tiny" / "taxons" / "seed-0"
    wait_for_generation(first, 1, driver)
    child = int((first / LOCK_FILE).read_text())
    driver.kill()
    driver.wait()
    # at once, while the orphan may still finish its generation in flight
    again = taxons("campaign", tiny, "--method", "taxons")
    assert again.returncode == 0, again.stderr
    assert "2 runs" in again.stderr and "failed" not in again.stderr
    deadline = time.time() + 60
    while time.time() < deadline and _alive(child):
        time.sleep(0.1)
    assert not _alive(child)  # it stopped with its driver (SIGTERM), it was not left running
    straight = tmp_path / "straight"
    args = ["start", tmp_path / "tiny.toml", "--store", straight, "--quiet", "--workers", 1]
    assert taxons(*args, env=ONE_THREAD).returncode == 0
    assert_same_run(first, straight)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # a zombie is dead for this purpose
    with open(f"/proc/{pid}/stat") as f:
        return f.read().split(")")[-1].split()[0] != "Z"


def test_a_run_whose_store_is_held_waits_for_it(tmp_path):
    import threading

    from taxons.io.store import StoreLock
    from taxons.run.campaign import CampaignRun
    from taxons.run.scheduler import wait_for_store

    store = tmp_path / "s"
    store.mkdir()
    held = StoreLock(store)
    held.acquire()
    run = CampaignRun(
        job_file=tmp_path / "j.toml", job_name="j", method="ns", seed=0, generations=1, store=store
    )
    said: list[str] = []
    waiter = threading.Thread(target=wait_for_store, args=(run, [], said.append))
    waiter.start()
    waiter.join(1.0)
    assert waiter.is_alive() and said == [
        f"j ns seed 0: waiting: {store}: in use by a " + (f"running taxons (pid {os.getpid()})")
    ]
    held.release()
    waiter.join(5.0)
    assert not waiter.is_alive()
    stopped = [signal.SIGTERM]  # a stopped campaign does not wait
    held.acquire()
    wait_for_store(run, stopped, said.append)
    held.release()


@pytest.mark.slow
def test_report_writes_figures_tables_and_tests(tiny, tmp_path):
    assert taxons("campaign", tiny).returncode == 0
    out = tmp_path / "report"
    result = taxons("report", tiny, "--out", out)
    assert result.returncode == 0, result.stderr
    for name in (
        "tiny-coverage.png",
        "tiny-coverage.svg",
        "tiny-final.png",
        "tiny-final.svg",
        "tiny-heatmap.png",
        "tiny-table.md",
        "tiny-table.csv",
        "tiny-tests.md",
        "tiny-tests.csv",
        "tiny-seeds.md",
        "tiny-seeds.csv",
        "report.md",
    ):
        if name.endswith(".csv"):  # a header and at least one row
            assert len((out / name).read_text().strip().splitlines()) >= 2, name
        else:
            assert (out / name).stat().st_size > 50, name
    with open(out / "tiny-table.csv") as f:
        rows = {r["method"]: r for r in csv.DictReader(f)}
    assert set(rows) == {"taxons", "rs"} and rows["rs"]["seeds"] == "2"
    finals = []
    for seed in (0, 1):
        with Store.open(tmp_path / "runs" / "tiny" / "rs" / f"seed-{seed}") as s:
            finals.append(s.history()["coverage"][-1])
    assert float(rows["rs"]["mean"]) == pytest.approx(np.mean(finals))
    # one row per seed, one column per method: the same finals as the stores'
    with open(out / "tiny-seeds.csv") as f:
        seeds = list(csv.DictReader(f))
    assert [int(r["seed"]) for r in seeds] == [0, 1]
    assert [float(r["rs"]) for r in seeds] == pytest.approx(finals)
    assert "| seed | taxons | rs |" in (out / "tiny-seeds.md").read_text()
    with open(out / "tiny-tests.csv") as f:
        (pair,) = list(csv.DictReader(f))
    assert float(pair["p_holm"]) >= float(pair["p"])
    # the same report from one store and from the campaign's directory
    single = taxons("report", tmp_path / "runs" / "tiny" / "rs" / "seed-0", "--out", out / "one")
    assert single.returncode == 0, single.stderr
    # variants of one experiment in one table: every row is job:method
    both = taxons("report", tiny, "--out", out / "cmp", "--compare", "variants")
    assert both.returncode == 0, both.stderr
    with open(out / "cmp" / "variants-table.csv") as f:
        assert {r["method"] for r in csv.DictReader(f)} == {"tiny:taxons", "tiny:rs"}
    bad = taxons("report", tiny, "--out", out / "bad", "--compare", "a/b")
    assert bad.returncode == 2 and "--compare" in bad.stderr and not (out / "bad").exists()
    # one method against the others: with two methods, the one pair either way
    against = taxons("report", tiny, "--out", out / "vs", "--against", "rs")
    assert against.returncode == 0, against.stderr
    assert "over the pairs with rs" in (out / "vs" / "tiny-tests.md").read_text()
    unknown = taxons("report", tiny, "--out", out / "vs", "--against", "ns")
    assert unknown.returncode == 2 and "--against ns: not a method of tiny" in unknown.stderr
    assert "over the pairs with rs" in (out / "vs" / "tiny-tests.md").read_text()
    missing = taxons("report", tmp_path / "nothing", "--out", out / "x")
    assert missing.returncode == 2 and "no such store" in missing.stderr
    assert not (out / "x").exists()
    elsewhere = taxons("report", tiny, "--out", out / "h", "--heatmap", tmp_path / "runs")
    assert elsewhere.returncode == 2 and "not one of the stores" in elsewhere.stderr
    # the report keeps one digest per run, and makes the same tables from them without stores
    assert len(list((out / "runs").glob("*.run.npz"))) == 4
    again = taxons("report", out / "runs", "--out", out / "again")
    assert again.returncode == 0, again.stderr
    for name in ("tiny-table.csv", "tiny-tests.csv", "tiny-seeds.csv", "tiny-table.md"):
        assert (out / "again" / name).read_text() == (out / name).read_text(), name
    # a store beside its own digest is the same run twice: refused, nothing written
    twice = taxons("report", tiny, out / "runs", "--out", out / "twice")
    assert twice.returncode == 2 and "the same run twice" in twice.stderr
    assert not (out / "twice").exists()
    (out / "broken.run.npz").write_bytes(b"PK\x03\x04 cut short")
    broken = taxons("report", out / "broken.run.npz", "--out", out / "again")
    assert broken.returncode == 2 and "broken.run.npz: not a readable run digest" in broken.stderr
    assert (out / "again" / "tiny-table.csv").read_text() == (out / "tiny-table.csv").read_text()
    # what a reader needs beside the numbers: the budget, and what 2 seeds can show
    table = (out / "tiny-table.md").read_text()
    assert "stop at 4 generations; the paper's column is its figure at its full budget" in table
    tests = (out / "tiny-tests.md").read_text()
    assert "With 2 seeds a side the smallest two-sided p the test can give is 0.333" in tests
    for name in ("tiny-table.csv", "tiny-tests.csv"):
        for value in (out / name).read_text().replace("\n", ",").split(",")[1:]:
            try:
                number = float(value)
            except ValueError:
                continue
            assert value == f"{number:.6g}", (name, value)  # no float noise


def test_a_module_beside_the_job_is_not_imported_unless_put_on_the_path(tiny, tmp_path):
    from taxons.run.scheduler import child_command, run_spec

    marker = tmp_path / "imported"
    (tmp_path / "beside.py").write_text(f"open({str(marker)!r}, 'w').close()\n")
    (tmp_path / "tiny.toml").write_text(TINY_JOB.replace('name = "maze"', 'name = "beside:Env"'))
    # the campaign's runs start as child_command says, from the working directory
    plan = load_campaign(tiny, only_methods=["taxons"], seeds=1)
    start = child_command(run_spec(plan, plan.runs[0]))
    result = subprocess.run(start, cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert result.returncode == 2 and "'beside:Env' cannot be loaded" in result.stderr
    assert not marker.exists()
    # the console script, as a user runs it (python -m would put the directory on the path)
    script = str(Path(sys.executable).with_name("taxons"))
    campaign = subprocess.run([script, "campaign", str(tiny)], cwd=tmp_path, capture_output=True)
    assert campaign.returncode == 2 and not marker.exists()
    # on the path on purpose, it is imported: a job naming module:Class runs that module
    env = {**os.environ, "PYTHONPATH": str(tmp_path)}
    chosen = subprocess.run(start, cwd=tmp_path, capture_output=True, text=True, env=env)
    assert marker.exists() and chosen.returncode == 2


CAMPAIGN_FILES = sorted((ROOT / "jobs" / "campaigns").glob("*.toml")) + sorted(
    (ROOT / "docs" / "notebook" / "jobs" / "campaigns").glob("*.toml")
)


@pytest.mark.parametrize("path", CAMPAIGN_FILES, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_shipped_campaign_loads_with_the_jobs_it_names(path):
    # a campaign names its jobs relative to itself: a moved file must still find them
    plan = load_campaign(path)
    assert plan.runs and all(run.job_file.is_file() and run.generations >= 1 for run in plan.runs)


AUTOGROUP = """
import subprocess, sys
from pathlib import Path
from taxons.run.scheduler import inherit_autogroup
Path("/proc/self/autogroup").write_text("7")  # this script's own session only
child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"],
                         start_new_session=True)
before = Path(f"/proc/{child.pid}/autogroup").read_text()
inherit_autogroup(child.pid)
print(before.split()[-1], Path(f"/proc/{child.pid}/autogroup").read_text().split()[-1])
child.kill()
"""


def test_a_campaigns_run_in_a_session_of_its_own_keeps_the_campaigns_autogroup_nice():
    import subprocess
    import sys
    from pathlib import Path

    if not Path("/proc/self/autogroup").exists():
        pytest.skip("this kernel schedules no autogroups")
    done = subprocess.run(
        [sys.executable, "-c", AUTOGROUP],
        capture_output=True,
        text=True,
        timeout=120,
        start_new_session=True,
    )
    assert done.returncode == 0, done.stderr
    # a new session starts at nice 0: the campaign's niceness had not reached its runs
    assert done.stdout.split() == ["0", "7"]
