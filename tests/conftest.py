import os
from pathlib import Path

# MuJoCo picks its GL back end on first import, and test modules import it before taxons does
os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
SMOKE_JOB = ROOT / "jobs" / "maze-smoke.toml"


def read_pbm(path: Path) -> np.ndarray:
    """A binary (P4) PBM as a bool array, True where the image is black."""
    data = path.read_bytes()
    tokens: list[bytes] = []
    pos = 0
    while len(tokens) < 3:
        end = data.index(b"\n", pos)
        line = data[pos:end]
        pos = end + 1
        if not line.startswith(b"#"):
            tokens += line.split()
    assert tokens[0] == b"P4", "not a binary PBM"
    width, height = int(tokens[1]), int(tokens[2])
    bits = np.unpackbits(np.frombuffer(data[pos:], np.uint8)).reshape(height, -1)
    return bits[:, :width].astype(bool)


@pytest.fixture(scope="session")
def maze_bitmap() -> np.ndarray:
    """The reference hard maze (200x200, True = wall) from the shared data folder."""
    path = Path(
        os.environ.get("TAXONS_MAZE_PBM", ROOT.parent / "shared" / "data" / "maze_hard.pbm")
    )
    if not path.exists():
        pytest.skip(f"reference maze bitmap not found at {path} (set TAXONS_MAZE_PBM)")
    return read_pbm(path)


#: A maze job small enough for subprocess tests: 20 robots of 100 steps, trainings every 2.
TINY_JOB = """
name = "tiny"
generations = 4
[search]
population = 20
[autoencoder]
train_interval = 2
epochs = 1
batch_size = 16
[environment]
name = "maze"
steps = 100
"""


def run_taxons(*args, timeout: float = 300, **kwargs):
    """Runs the ``taxons`` command in a child process; its output is captured as text."""
    import subprocess
    import sys

    return subprocess.run(
        [sys.executable, "-m", "taxons.cli", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=timeout,
        **kwargs,
    )


def make_run(job, env, path):
    """A new run in ``path`` (:func:`taxons.run.session.start_run`), to execute in this process:
    ``run.execute(InProcessPool(env), generations=N)``."""
    from taxons.run.session import start_run

    return start_run(job, env, path)


def run_generations(job, env, path, generations):
    """A run of ``generations`` in this process; returns it, its store still open."""
    from taxons.run.pool import InProcessPool

    run = make_run(job, env, path)
    run.execute(InProcessPool(env), generations=generations)
    return run


def wait_for_generation(store: Path, generation: int, proc, timeout: float = 300) -> None:
    """Waits until the store at ``store`` holds ``generation`` generations, failing with the
    process's output if ``proc`` ends first."""
    import time

    from taxons.io.store import Store

    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            output = (proc.stderr or proc.stdout).read()
            raise AssertionError(f"the process ended (exit {proc.returncode}): {output}")
        try:
            with Store.open(store) as s:
                if s.generations_done >= generation:
                    return
        except Exception:  # not created yet, or between two writes
            pass
        time.sleep(0.1)
    raise AssertionError(f"{store} never reached generation {generation}")


def pytest_collection_modifyitems(items):
    # under pytest-xdist (scripts/test), the Ray tests share one worker: two local Ray
    # instances at once would each claim a share of the machine's memory and cores, and the
    # second's start slowed the first's timed tests past their timeouts (CI, 2026-12-22). A test
    # on the ray_local instance joins the group even where its ray mark was forgotten.
    for item in items:
        uses_ray = "ray_local" in getattr(item, "fixturenames", ())
        if uses_ray or item.get_closest_marker("ray") is not None:
            item.add_marker(pytest.mark.xdist_group("ray"))


@pytest.fixture
def saved_figures(monkeypatch) -> dict:
    """The matplotlib figures the code under test saves, by file name, as it left them
    (after drawing, for their text and extents), each still written to its file."""
    import matplotlib.figure

    drawn: dict = {}
    save = matplotlib.figure.Figure.savefig

    def keep(fig, path, *args, **kwargs):
        save(fig, path, *args, **kwargs)
        drawn[Path(path).name] = fig

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", keep)
    return drawn
