import re
import shutil
import subprocess
import sys

import pytest

from taxons.core.methods import SURPRISE
from taxons.io.store import Store
from taxons.run.pool import InProcessPool
from tests.conftest import TINY_JOB, make_run, run_taxons

pytest.importorskip("rerun")

RERUN = shutil.which("rerun") or str(__import__("pathlib").Path(sys.executable).parent / "rerun")


EXPECTED = [
    "/metrics/coverage",
    "/metrics/archive_size",
    "/metrics/evaluations",
    "/metrics/ae_loss",
    "/selection/metric",
    "/selection/novelty/mean",
    "/world/map",
    "/world/axes",
    "/world/repertoire",
    "/latent/pca",
    "/latent/spread/code",
    "/latent/spread/scale",
    "/world/coverage",
    "/frames/comparison",
]


taxons = run_taxons


def rrd(*args) -> subprocess.CompletedProcess:
    return subprocess.run([RERUN, "rrd", *map(str, args)], capture_output=True, text=True)


def recording_id(path) -> str:
    out = rrd("print", path).stdout
    return re.search(r'Recording,\s*"taxons",\s*"([^"]+)"', out).group(1)


@pytest.mark.slow
def test_runs_write_a_verified_recording_that_resume_continues(tmp_path):
    job = tmp_path / "tiny.toml"
    job.write_text(TINY_JOB)
    store = tmp_path / "store"
    first = taxons("start", job, "--store", store, "--quiet", "--workers", 1, "--generations", 2)
    assert first.returncode == 0, first.stderr
    assert (store / "run.rrd").exists()
    verify = rrd("verify", store / "run.rrd")
    assert verify.returncode == 0, verify.stderr
    printed = rrd("print", store / "run.rrd").stdout
    for entity in EXPECTED:
        assert entity in printed, entity
    again = taxons("resume", store, "--quiet", "--workers", 1, "--generations", 4)
    assert again.returncode == 0, again.stderr
    second = store / "run-2.rrd"
    assert rrd("verify", second).returncode == 0
    # one recording across both files: the viewer opens them as one timeline
    assert recording_id(store / "run.rrd") == recording_id(second)
    verbose = rrd("print", "-vv", second).stdout
    assert "generation" in verbose
    # the surprise is logged in the generations that select by it (computed only there)
    with Store.open(store) as s:
        chose = s.history()["metric"]
    assert (chose[:2] != SURPRISE).all()  # no training yet: novelty only
    assert "/selection/surprise/max" not in printed
    assert ("/selection/surprise/max" in rrd("print", second).stdout) == (SURPRISE in chose[2:])


def test_recorder_logs_each_generation(tmp_path):
    import numpy as np

    from taxons.core.job import parse_job
    from taxons.envs.maze import HardMaze
    from taxons.io.recording import Recorder, recording_path

    job = parse_job(TINY_JOB)
    env = HardMaze(steps=100)
    with make_run(job, env, tmp_path / "s") as run:
        recorder = Recorder(
            store=run.path,
            run_id=run.store.run_id,
            environment="maze",
            bounds=env.spec.bounds,
            grid=50,
            every=2,
            reconstruct=run.state.autoencoder.reconstruct,
        )
        reports = []

        def log(report):
            reports.append(report)
            recorder.log(report, run.state.archive)

        run.execute(InProcessPool(env), generations=3, on_generation=log)
        recorder.close()
    assert len(reports) == 3
    for report in reports:
        assert report.novelty is not None and np.isfinite(report.novelty).all()
        # the surprise is computed where it selects, and only there
        assert (report.surprise is not None) == (report.metric == SURPRISE)
    assert recorder.path == tmp_path / "s" / "run.rrd"
    assert recording_path(tmp_path / "s") == tmp_path / "s" / "run-2.rrd"
    assert rrd("verify", recorder.path).returncode == 0


@pytest.mark.slow
def test_viewer_address_streams_as_well_as_writing_the_file(tmp_path):
    import socket

    import rerun as rr

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    # a gRPC server standing in for a viewer, as `rerun` itself runs one
    server = rr.RecordingStream("viewer-stand-in")
    url = server.serve_grpc(grpc_port=port)
    job = tmp_path / "tiny.toml"
    job.write_text(TINY_JOB)
    store = tmp_path / "store"
    result = taxons(
        "start",
        job,
        "--store",
        store,
        "--quiet",
        "--workers",
        1,
        "--generations",
        2,
        "--viewer-address",
        url,
    )
    assert result.returncode == 0, result.stderr
    assert rrd("verify", store / "run.rrd").returncode == 0
    server.disconnect()


def test_repertoire_points_are_sized_from_the_bounds(tmp_path):
    import numpy as np

    from taxons.io.recording import Recorder

    sizes = {}
    for name, bounds in (
        ("maze", [[0.0, 600.0], [0.0, 600.0]]),
        ("ant", [[-3.5, 3.5], [-3.5, 3.5]]),
        ("kuka", [[0.1, 1.1], [-0.45, 0.45]]),
    ):
        (tmp_path / name).mkdir()
        recorder = Recorder(
            store=tmp_path / name,
            run_id="00000000-0000-0000-0000-000000000001",
            environment=name,
            bounds=np.array(bounds),
            grid=50,
        )
        sizes[name] = recorder.point_radius
        recorder.close()
    # 4 world units on the maze (a view fitted to the arena shows them 3-4 px across); the
    # ant's and the kuka's in proportion to their arenas
    assert sizes["maze"] == 4.0
    assert sizes["ant"] == 7.0 / 150 and sizes["kuka"] == 1.0 / 150


def test_code_spread_is_relative_and_colours_follow_the_direction():
    import numpy as np

    from taxons.io.recording import direction_colours, relative_spread

    rng = np.random.default_rng(0)
    healthy = rng.normal(0, 15, (200, 3))
    collapsed = -1.758 + rng.normal(0, 0.002, (200, 3))
    tiny = rng.normal(0, 0.007, (200, 3))  # an untrained network's small codes
    assert (relative_spread(healthy) > 0.8).all() and (relative_spread(collapsed) < 0.01).all()
    # a small code spread around 0 is not a collapsed one: the measure ignores the scale
    assert (relative_spread(tiny) > 0.8).all()
    bounds = np.array([[-3.5, 3.5], [-3.5, 3.5]])
    east, north, west = direction_colours([[3, 0], [0, 3], [-3, 0]], (0, 0), bounds)
    assert len({tuple(east), tuple(north), tuple(west)}) == 3
    near, far = direction_colours([[0.1, 0], [3, 0]], (0, 0), bounds)
    assert near.astype(int).sum() < far.astype(int).sum()  # dark near the start


FILL_THE_DISK = """
import sys
import numpy as np
import taxons.io.recording.files
from taxons.io.recording import Recorder
taxons.io.recording.files.FLUSH_TIMEOUT = 5.0  # where rerun waits on its stopped writer
recorder = Recorder(store=__import__("pathlib").Path(sys.argv[1]),
                    run_id="00000000-0000-0000-0000-000000000002", environment="maze",
                    bounds=np.array([[0.0, 600.0], [0.0, 600.0]]), grid=50)
rng = np.random.default_rng(0)
try:
    for g in range(200):
        recorder.stream.log("frames/comparison", recorder.rr.Image(
            rng.integers(0, 255, (64, 256, 3), dtype=np.uint8)))
        recorder.flush()
except OSError as exc:
    print(exc.errno, g, flush=True)
    # as the CLI leaves after such a failure: at a normal exit rerun waits on its stopped writer
    import os
    os._exit(0)
"""


def test_a_full_disk_under_the_recording_is_one_oserror_and_no_rerun_lines(tmp_path):
    mount = tmp_path / "small"
    mount.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=256k", "tmpfs", str(mount)]).returncode:
        pytest.skip("cannot mount a small tmpfs here (needs root)")
    try:
        result = subprocess.run(
            [sys.executable, "-c", FILL_THE_DISK, str(mount)], capture_output=True, text=True
        )
    finally:
        subprocess.run(["umount", str(mount)])
    assert result.returncode == 0, result.stderr
    errno, generation = map(int, result.stdout.split())
    # ENOSPC, raised once the file writer stopped (256 kB hold a few dozen 48 kB images)
    assert errno == 28 and 0 < generation < 200
    # rerun's own writer logged nothing: the one line is the CLI's, from the OSError
    assert result.stderr == ""


def test_each_snapshot_says_which_generation_the_world_panels_show(tmp_path, monkeypatch):
    from taxons.core.job import parse_job
    from taxons.envs.maze import HardMaze
    from taxons.io.recording import snapshot_shown
    from taxons.run.session import recorder_for

    job = parse_job(TINY_JOB)
    env = HardMaze(steps=100)
    with make_run(job, env, tmp_path / "s") as run:
        recorder = recorder_for(run)
        recorder.every = 2
        notes = {}
        log = recorder.stream.log

        def logged(entity, value, *args, **kwargs):
            if entity == "notes":
                notes[len(reports)] = value.as_component_batches()[0].as_arrow_array()[0]
            return log(entity, value, *args, **kwargs)

        monkeypatch.setattr(recorder.stream, "log", logged)
        reports = []

        def on(report):
            recorder.log(report, run.state.archive)
            reports.append(report)

        run.execute(InProcessPool(env), generations=4, on_generation=on)
        recorder.close()
    # generations 0 and 2 (every 2) and 3 (the budget's last); the first training is in 1
    assert sorted(notes) == [0, 2, 3]
    assert "show generation 0 (#0)" in str(notes[0]) and "No training yet" in str(notes[0])
    assert "show generation 2 (#2)" in str(notes[2]) and "No training yet" not in str(notes[2])
    assert [snapshot_shown(g, 40) for g in (0, 9, 10, 24, 39)] == [0, 0, 10, 20, 39]
