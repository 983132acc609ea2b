"""End to end: the CLI as a user runs it, on the smoke job, with real worker processes."""

import json
import os
import re
import shutil
import subprocess
import sys

import h5py
import numpy as np
import pytest
from click.testing import CliRunner

from taxons.cli import main
from taxons.core.coverage import coverage
from taxons.core.job import load_job, parse_job
from taxons.io.store import HISTORY_FIELDS
from tests.conftest import SMOKE_JOB, TINY_JOB

pytestmark = pytest.mark.slow


def run(*args: str, env: dict | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "taxons.cli", *args],
        capture_output=True,
        text=True,
        timeout=600,
        env=env,
    )


@pytest.fixture(scope="module")
def smoke_stores(tmp_path_factory):
    """The smoke job run with one and with two workers."""
    root = tmp_path_factory.mktemp("runs")
    stores = {}
    for workers in (1, 2):
        store = root / f"w{workers}"
        result = run(
            "start", str(SMOKE_JOB), "--store", str(store), "--workers", str(workers), "--quiet"
        )
        assert result.returncode == 0, result.stderr
        stores[workers] = store
    return stores


def test_smoke_run_store_layout(smoke_stores):
    job = load_job(SMOKE_JOB)
    q, gens = job.search.archive_per_generation, job.generations
    n = q * gens
    with h5py.File(smoke_stores[2] / "archive.h5", "r") as f:
        arc = f["archive"]
        assert arc["params"].shape == (n, 42) and arc["params"].dtype == np.float32
        assert arc["frames"].shape == (n, 64, 64, 3) and arc["frames"].dtype == np.uint8
        assert arc["latents"].shape == (n, 10) and arc["latents"].dtype == np.float32
        assert arc["positions"].shape == (n, 2) and arc["positions"].dtype == np.float32
        assert arc["generation"][()].tolist() == np.repeat(np.arange(gens), q).tolist()
        assert np.isin(arc["metric"][()], [0, 1]).all() and np.isfinite(arc["score"][()]).all()
        hist = f["history"]
        assert set(HISTORY_FIELDS) <= set(hist)
        assert hist["generation"][()].tolist() == list(range(gens))
        assert hist["archive_size"][()].tolist() == [q * (g + 1) for g in range(gens)]
        assert hist["evaluations"][-1] == gens * job.search.population
        trained = ~np.isnan(hist["ae_loss"][()])
        assert np.flatnonzero(trained).tolist() == [3, 7, 11]
        assert (hist["metric"][:4] == 0).all() and set(hist["metric"][4:]) == {0, 1}
        bounds = f.attrs["bounds"]
        for g in range(gens):
            expected = coverage(arc["positions"][: q * (g + 1)], bounds, 50)
            assert hist["coverage"][g] == pytest.approx(expected)
        assert np.all(np.diff(hist["wall_time"][()]) > 0)
        assert parse_job(f.attrs["job"]) == job
        assert (f.attrs["seed"], f.attrs["environment"], f.attrs["method"]) == (0, "maze", "taxons")
        assert f.attrs["version"] and f.attrs["format_version"] == 2
        # the archived frames are the frames of the archived policies
        from taxons.envs.maze import HardMaze

        replay = HardMaze(**job.environment.options).evaluate(arc["params"][::7])
        assert np.array_equal(replay.frames, arc["frames"][::7])
        assert np.array_equal(replay.positions, arc["positions"][::7])


def test_results_do_not_depend_on_the_number_of_workers(smoke_stores):
    with (
        h5py.File(smoke_stores[1] / "archive.h5") as a,
        h5py.File(smoke_stores[2] / "archive.h5") as b,
    ):
        for name in ("params", "frames", "latents", "positions", "generation", "score", "metric"):
            assert np.array_equal(a[f"archive/{name}"][()], b[f"archive/{name}"][()]), name
        for name in ("coverage", "metric", "evaluations", "archive_size", "ae_loss"):
            assert np.array_equal(
                a[f"history/{name}"][()], b[f"history/{name}"][()], equal_nan=True
            )


def test_status(smoke_stores):
    result = CliRunner().invoke(main, ["status", str(smoke_stores[1]), "--json"])
    assert result.exit_code == 0, result.output
    status = json.loads(result.output)
    job = load_job(SMOKE_JOB)
    assert status["generation"] == job.generations
    assert status["evaluations"] == job.generations * job.search.population
    assert status["archive_size"] == job.generations * job.search.archive_per_generation
    with h5py.File(smoke_stores[1] / "archive.h5") as f:
        assert status["coverage"] == pytest.approx(f["history/coverage"][-1])
    # the time, in total and by part, is the history's (every session of the run)
    with h5py.File(smoke_stores[1] / "archive.h5") as f:
        assert status["time"]["seconds"] == pytest.approx(f["history/wall_time"][-1])
        assert status["time"]["autoencoder"] == pytest.approx(
            f["history/time_autoencoder"][()].sum()
        )
    parts = sum(status["time"][p] for p in ("evaluate", "autoencoder", "novelty", "store"))
    assert 0 < parts <= status["time"]["seconds"] * 1.01
    # what the run ran on, for a reader to tell why two runs of one seed differ
    (session,) = status["provenance"]
    assert session["generation"] == 0 and session["torch_threads"] >= 1
    assert session["numpy"] == np.__version__ and session["torch_cpu_capability"]
    assert (status["generations"], status["state"]) == (12, "done")
    assert status["seconds_to_go"] == 0
    text = CliRunner().invoke(main, ["status", str(smoke_stores[1])])
    assert text.exit_code == 0 and "coverage" in text.output and "to go" not in text.output
    assert "generation 12 of 12 (done)" in text.output
    assert "ran on (sessions from generation 0): " in text.output
    assert "search time" in text.output and "autoencoder" in text.output
    at = CliRunner().invoke(
        main, ["status", str(smoke_stores[1]), "--json", "--at", "4", "--at", "12"]
    )
    points = json.loads(at.output)["at"]
    assert [p["generation"] for p in points] == [4, 12]
    assert [p["archive_size"] for p in points] == [20, 60]
    assert points[1]["coverage"] == status["coverage"]
    beyond = CliRunner().invoke(main, ["status", str(smoke_stores[1]), "--at", "13"])
    assert beyond.exit_code == 2 and "has 12 generations" in beyond.output
    # each --at is answered: the ones the store has, then one error line per one it lacks
    mixed = CliRunner().invoke(
        main, ["status", str(smoke_stores[1]), "--at", "4", "--at", "13", "--at", "50"]
    )
    assert mixed.exit_code == 2 and "after 4 generations: archive 20" in mixed.output
    assert (
        "--at 13: the store has 12" in mixed.output and "--at 50: the store has 12" in mixed.output
    )


def test_status_says_whether_a_run_is_done_running_or_stopped(smoke_stores):
    from taxons.io.store import StoreLock
    from taxons.tools.status import run_state as _run_state

    store = smoke_stores[1]
    assert _run_state(store, 12, 12) == "done"
    assert _run_state(store, 5, 12) == "stopped"
    held = StoreLock(store)
    held.acquire()
    try:
        assert _run_state(store, 5, 12) == "running"
        many = CliRunner().invoke(main, ["status", str(store.parent), "--json"])
        (row,) = [r for r in json.loads(many.output)["stores"] if r["store"] == str(store)]
        assert (row["generation"], row["generations"], row["state"]) == (12, 12, "done")
    finally:
        held.release()


def test_start_refuses_an_existing_store_without_force(smoke_stores):
    store = smoke_stores[1]
    before = (store / "archive.h5").read_bytes()
    result = run("start", str(SMOKE_JOB), "--store", str(store))
    assert result.returncode == 2
    assert "already there" in result.stderr and "--force" in result.stderr
    assert (store / "archive.h5").read_bytes() == before


def test_force_replaces_and_overrides_apply(tmp_path):
    store = tmp_path / "s"
    args = ["start", str(SMOKE_JOB), "--store", str(store), "--workers", "1", "--quiet"]
    assert run(*args, "--generations", "2").returncode == 0
    result = run(*args, "--generations", "3", "--seed", "9", "--force")
    assert result.returncode == 0, result.stderr
    with h5py.File(store / "archive.h5") as f:
        assert f["history/generation"].shape == (3,)
        assert f.attrs["seed"] == 9 and parse_job(f.attrs["job"]).generations == 3


def test_default_store_is_under_store_slash_job_name(tmp_path):
    job = tmp_path / "tiny.toml"
    job.write_text(
        SMOKE_JOB.read_text()
        .replace('name = "maze-smoke"', 'name = "tiny"')
        .replace("generations = 12", "generations = 1")
    )
    result = subprocess.run(
        [sys.executable, "-m", "taxons.cli", "start", str(job), "--quiet", "--workers", "1"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert result.returncode == 0, result.stderr
    assert (tmp_path / "store" / "tiny" / "archive.h5").exists()


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda t: "bogus = 1\n" + t, "bogus: unknown key"),
        (lambda t: t + "\nbogus = 1\n", "environment.bogus: unknown option for 'maze'"),
        (lambda t: t.replace("population = 40", 'population = "forty"'), "search.population"),
        (lambda t: t.replace("steps = 400", "steps = -4"), "environment.steps"),
        (lambda t: t.replace("steps = 400", "stepz = 400"), "environment.stepz: unknown option"),
        (lambda t: t.replace("steps = 400", "steps = 4.5"), "environment.steps"),
        (
            lambda t: t.replace('name = "maze"\nsteps', 'name = "mazee"\nsteps'),
            "unknown environment",
        ),
        (lambda t: t.replace('method = "taxons"', 'method = "nope"'), "method"),
        # a module:Class that names no environment class
        (
            lambda t: t.replace('name = "maze"\nsteps', 'name = "builtins:dict"\nsteps'),
            "'builtins:dict' is not an environment class",
        ),
        (
            lambda t: t.replace('name = "maze"\nsteps', 'name = "os.path:join"\nsteps'),
            "'os.path:join' is not an environment class (it is a function)",
        ),
        (
            lambda t: t.replace('name = "maze"\nsteps = 400', 'name = "argparse:Namespace"'),
            "'argparse:Namespace' is not an environment class: it has no spec",
        ),
    ],
)
def test_bad_job_files_write_nothing(tmp_path, edit, message):
    job = tmp_path / "job.toml"
    job.write_text(edit(SMOKE_JOB.read_text()))
    store = tmp_path / "store"
    result = CliRunner().invoke(main, ["start", str(job), "--store", str(store)])
    assert result.exit_code == 2
    assert message in result.output and "taxons: error:" in result.output
    assert len(result.output.strip().splitlines()) == 1
    assert not store.exists()


@pytest.mark.parametrize(
    "setup, message",
    [
        (lambda p: None, "no such store"),
        (lambda p: p.mkdir(), "not a store"),
        (lambda p: (p.mkdir(), (p / "archive.h5").write_bytes(b"not hdf5")), "cannot be opened"),
    ],
)
def test_status_of_bad_stores(tmp_path, setup, message):
    path = tmp_path / "s"
    setup(path)
    result = CliRunner().invoke(main, ["status", str(path)])
    assert result.exit_code == 2 and message in result.output


def test_missing_job_file(tmp_path):
    result = CliRunner().invoke(main, ["start", str(tmp_path / "none.toml")])
    assert result.exit_code == 2 and "job file not found" in result.output


def test_a_second_signal_during_shutdown_still_stops_with_the_signals_code(tmp_path, monkeypatch):
    # the pool and the store close after the search loop; a Ctrl-C then must meet the run's
    # own handler (exit 128 + signal at once), not Python's default ("Aborted!", exit 1)
    import signal

    from taxons.io.store import Store
    from taxons.run.pool import EvaluatorPool

    seen = {}
    for cls, name in ((EvaluatorPool, "pool"), (Store, "store")):
        original = cls.close

        def close(self, *args, _original=original, _name=name, **kwargs):
            seen.setdefault(_name, signal.getsignal(signal.SIGINT))
            return _original(self, *args, **kwargs)

        monkeypatch.setattr(cls, "close", close)
    before = signal.getsignal(signal.SIGINT)
    job = tmp_path / "job.toml"
    job.write_text(TINY_JOB)
    result = CliRunner().invoke(
        main, ["start", str(job), "--store", str(tmp_path / "s"), "--quiet", "--workers", "1"]
    )
    assert result.exit_code == 0, result.output
    from taxons.run.control import StopRequest

    for closed in ("pool", "store"):
        assert isinstance(getattr(seen[closed], "__self__", None), StopRequest), seen[closed]
    assert signal.getsignal(signal.SIGINT) is before  # and put back afterwards


@pytest.mark.parametrize(
    "change, args, message",
    [
        (("", "[coverage]\ngrid = 100000\n"), (), "coverage.grid: the run would need"),
        (("batch_size = 64", "batch_size = 64\nlatent_dim = 100000000"), (), "latent_dim: the run"),
        (("population = 40", "population = 10000000"), (), "search.population: the run"),
        (("batch_size = 64", 'batch_size = 64\ndevice = "cuda:7"'), (), "'cuda:7', but this"),
        (("", ""), ("--workers", "64"), "--workers 64: more than the job's population (40"),
    ],
)
def test_impossible_jobs_write_nothing(tmp_path, change, args, message):
    old, new = change
    text = SMOKE_JOB.read_text()
    job = tmp_path / "job.toml"
    job.write_text(text.replace(old, new) if old else text + new)
    store = tmp_path / "store"
    result = run("start", str(job), "--store", str(store), "--quiet", *args)
    assert result.returncode == 2
    (line,) = result.stderr.strip().splitlines()
    assert line.startswith("taxons: error:") and message in line
    assert not store.exists()


@pytest.mark.parametrize("value", ["inf", "nan", "0", "-1", "1e9"])
def test_impossible_worker_timeouts_are_refused(tmp_path, value):
    store = tmp_path / "store"
    result = run("start", str(SMOKE_JOB), "--store", str(store), "--worker-timeout", value)
    assert result.returncode == 2 and "--worker-timeout" in result.stderr
    assert not store.exists()


def test_status_of_a_directory_of_stores(smoke_stores):
    root = smoke_stores[1].parent
    text = CliRunner().invoke(main, ["status", str(root)])
    assert text.exit_code == 0, text.output
    lines = text.output.strip().splitlines()
    assert len(lines) == 3 and all("generation 12 of 12 (done)" in line for line in lines[:2])
    assert lines[2].endswith("2 stores, 2 finished; 24 of 24 generations (100 %)")
    assert "to go" not in text.output
    listed = json.loads(CliRunner().invoke(main, ["status", str(root), "--json"]).output)
    assert [r["generation"] for r in listed["stores"]] == [12, 12]
    single = json.loads(CliRunner().invoke(main, ["status", str(smoke_stores[1]), "--json"]).output)
    assert single["seed"] == 0  # an integer, as the job has it


def test_every_command_shows_an_example_in_its_help():
    for name, command in main.commands.items():
        assert "Example" in (command.epilog or ""), name
        assert f"taxons {name} " in command.epilog, name


def test_a_novelty_k_beyond_the_first_generation_is_said_at_start(tmp_path):
    job = tmp_path / "tiny.toml"
    job.write_text(TINY_JOB.replace("population = 20", "population = 20\nnovelty_k = 30"))
    args = ["start", str(job), "--quiet", "--workers", "1", "--generations", "1"]
    wide = run(*args, "--store", str(tmp_path / "a"))
    assert wide.returncode == 0, wide.stderr
    note = "search.novelty_k = 30 is more than the 19 other policies the first generation has"
    assert note in wide.stderr and "(generation 3)" in wide.stderr
    job.write_text(TINY_JOB)
    plain = run(*args, "--store", str(tmp_path / "b"))
    assert plain.returncode == 0 and "search.novelty_k" not in plain.stderr


def run_in_terminal(*args: str, rows: int, columns: int) -> str:
    """``taxons ARGS`` with stdout and stderr on a pseudo-terminal of ``rows`` x ``columns``
    (as it reports them); what it wrote there."""
    import fcntl
    import pty
    import select
    import struct
    import termios

    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", rows, columns, 0, 0))
    process = subprocess.Popen(
        [sys.executable, "-m", "taxons.cli", *args], stdout=slave, stderr=slave, close_fds=True
    )
    os.close(slave)
    out = b""
    while True:
        ready, _, _ = select.select([master], [], [], 1.0)
        if ready:
            try:
                chunk = os.read(master, 65536)
            except OSError:  # the other side closed: the process has ended
                break
            if not chunk:
                break
            out += chunk
        elif process.poll() is not None:
            break
    assert process.wait(timeout=600) == 0, out.decode(errors="replace")[-2000:]
    os.close(master)
    return out.decode(errors="replace")


def test_a_terminal_that_reports_no_size_still_gets_the_progress_bar(tmp_path):
    # tqdm's dynamic width read 0 columns there and drew nothing, for the whole run
    job = tmp_path / "tiny.toml"
    job.write_text(TINY_JOB)
    shown = run_in_terminal(
        "start", str(job), "--store", str(tmp_path / "s"), "--workers", "1", rows=0, columns=0
    )
    assert "4/4 [" in shown, shown[-2000:]
    assert "generation " not in shown  # the bar, not the plain lines of a pipe


def test_progress_without_a_terminal_is_plain_lines(tmp_path):
    job = tmp_path / "tiny.toml"
    job.write_text(TINY_JOB)
    result = run("start", str(job), "--store", str(tmp_path / "s"), "--workers", "1")
    assert result.returncode == 0, result.stderr
    # stderr is a pipe here, as in a campaign's log: what starts is said, then whole lines
    assert "starting the evaluators (maze, 1 process)" in result.stderr
    assert "\r" not in result.stderr
    lines = [line for line in result.stderr.splitlines() if line.startswith("generation ")]
    assert [line.split(":")[0] for line in lines] == [f"generation {g} of 4" for g in (1, 2, 3, 4)]
    assert all("metric novelty" in line or "metric surprise" in line for line in lines)


def test_view_names_what_it_cannot_show(smoke_stores, tmp_path):
    # each refusal comes before a viewer is started, in one line, exit code 2
    store = smoke_stores[1]
    beyond = run("view", str(store), "--at", "999", "--screenshot", str(tmp_path / "x.png"))
    assert beyond.returncode == 2 and "--at 999: the store has" in beyond.stderr
    missing = run("view", str(tmp_path / "nothing"))
    assert missing.returncode == 2 and "nothing" in missing.stderr
    nowhere = run("view", str(store), "--screenshot", str(tmp_path / "no" / "x.png"))
    assert nowhere.returncode == 2 and "no such directory" in nowhere.stderr
    size = run("view", str(store), "--window-size", "big")
    assert size.returncode == 2 and "WIDTHxHEIGHT" in size.stderr
    bare = tmp_path / "bare"
    shutil.copytree(store, bare, ignore=shutil.ignore_patterns("*.rrd", "lock"))
    unrecorded = run("view", str(bare))
    assert unrecorded.returncode == 2 and "no recording (run*.rrd)" in unrecorded.stderr
    assert not (tmp_path / "x.png").exists()


def test_view_without_a_display_says_so_and_how_to_see_the_run(smoke_stores):
    store = smoke_stores[1]
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    done = run("view", str(store), env=env)
    assert done.returncode == 1, done.stderr  # as every viewer failure
    (line,) = done.stderr.strip().splitlines()
    assert line == (
        "taxons: error: no display to open the viewer's window on (DISPLAY and WAYLAND_DISPLAY "
        f"are unset): 'taxons view {store} --screenshot FILE.png' draws it headless, or copy "
        f"{store}/run*.rrd to a machine with a display and open them with 'rerun'"
    )


def test_a_training_the_divergence_guard_undoes_is_said_and_the_run_goes_on(tmp_path):
    # Adam steps of 1e3 throw every training off: each is undone, and said to be
    job = tmp_path / "job.toml"
    job.write_text(
        TINY_JOB.replace(
            "[autoencoder]\n", "[autoencoder]\nlearning_rate = 1000.0\ndivergence_guard = 1.5\n"
        )
    )
    result = CliRunner().invoke(
        main, ["start", str(job), "--store", str(tmp_path / "s"), "--quiet", "--workers", "1"]
    )
    assert result.exit_code == 0, result.output
    said = [line for line in result.output.splitlines() if "undone" in line]
    assert [line.split(":")[0] for line in said] == ["generation 2", "generation 4"], result.output
    assert "autoencoder.divergence_guard" in said[0]


def test_a_ctrl_c_during_a_training_says_it_waits_for_the_training(tmp_path):
    # a Ctrl-C that lands in the second training (int@training:1, after generation 3 of
    # the tiny job, which trains every 2): the stop waits for it and says so, with the time
    # the first training took
    from tests.conftest import run_taxons

    job = tmp_path / "job.toml"
    job.write_text(TINY_JOB.replace("generations = 4", "generations = 6"))
    store = tmp_path / "s"
    env = {**os.environ, "TAXONS_FAULT": "int@training:1"}
    done = run_taxons("start", job, "--store", store, "--workers", "1", env=env)
    assert done.returncode == 130, done.stderr
    line = next(x for x in done.stderr.splitlines() if x.startswith("SIGINT: "))
    assert re.fullmatch(
        r"SIGINT: stopping after this generation and its training \(about \d+ s\) "
        r"\(again to stop at once\)",
        line,
    ), line
    assert "stopped after generation 4; continue with: taxons resume" in done.stderr
    # a Ctrl-C in a generation without a training says nothing more
    env["TAXONS_FAULT"] = "int@checkpoint:0"
    again = run_taxons("start", job, "--store", tmp_path / "t", "--workers", "1", env=env)
    assert again.returncode == 130
    assert "SIGINT: stopping after this generation (again to stop at once)" in again.stderr
