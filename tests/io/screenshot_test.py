"""What a user sees: a run's recordings opened in the real rerun viewer by ``taxons view``, at a
chosen generation, and screenshotted by a headless viewer.

Needs a Vulkan driver (``mesa-vulkan-drivers`` on Debian gives the CPU's lavapipe): rerun's GL
backend cannot draw the viewer's R32Float textures. No X server is needed.
"""

from pathlib import Path

import numpy as np
import pytest

from tests.conftest import TINY_JOB, run_taxons

pytestmark = pytest.mark.slow
pytest.importorskip("rerun")


def vulkan_available() -> bool:
    icd = Path("/usr/share/vulkan/icd.d")
    return icd.is_dir() and any(icd.glob("*.json"))


@pytest.fixture(scope="module")
def tiny_store(tmp_path_factory):
    if not vulkan_available():
        pytest.skip("no Vulkan driver here (apt install mesa-vulkan-drivers)")
    root = tmp_path_factory.mktemp("view")
    job = root / "tiny.toml"
    job.write_text(TINY_JOB)
    store = root / "store"
    result = run_taxons("start", job, "--store", store, "--quiet", "--workers", 1)
    assert result.returncode == 0, result.stderr
    return store


def screenshot(store: Path, out: Path, *args) -> np.ndarray:
    from PIL import Image

    result = run_taxons("view", store, "--screenshot", out, *args)
    if result.returncode and "adapter" in result.stderr:
        # the machine's graphics, not the recording
        pytest.skip(f"the viewer cannot draw here: {result.stderr.strip().splitlines()[-1]}")
    assert result.returncode == 0 and out.exists(), result.stderr[-2000:]
    # the viewer's own log lines stay out; only taxons' note of the snapshot shown may be there
    lines = result.stderr.splitlines()
    assert all(line.startswith("note: ") for line in lines), result.stderr
    return np.asarray(Image.open(out).convert("RGB")).astype(int)


def near(image: np.ndarray, colour, tolerance=12) -> np.ndarray:
    return np.abs(image - np.asarray(colour)).max(axis=2) <= tolerance


def saturated(image: np.ndarray) -> np.ndarray:
    return (image.max(axis=2) - image.min(axis=2)) > 90


def test_the_viewer_shows_the_repertoire_and_the_coverage_grid_on_the_map(tiny_store, tmp_path):
    image = screenshot(tiny_store, tmp_path / "shot.png")
    height, width, _ = image.shape
    assert (width, height) == (2400, 1300)  # the window, one pixel a point
    # the maze's floor (245 grey) fills much of two views: the repertoire's and the grid's
    floor = near(image, (245, 245, 245), 4)
    assert floor.mean() > 0.01
    # the repertoire's points, coloured by direction (saturated hues), in the middle column
    middle = slice(width // 3, 2 * width // 3)
    assert saturated(image[:, middle]).sum() > 20
    # the map is fitted to its view: the floor spans most of the repertoire panel's width
    rows = floor[: height // 2, middle]
    assert rows.sum(axis=1).max() > 0.5 * (width // 3)
    # reached cells: see-through green (40, 170, 60, alpha 170) as the viewer blends it over
    # the floor, so the map is under the grid (over the viewer's black it is far darker), in
    # the right-hand column only
    green = near(image, (153, 199, 156), 16)
    assert green[:, 2 * width // 3 :].sum() > 50 and green[:, : width // 3].sum() == 0
    # the frames and their reconstructions: the robot's blue
    blue = near(image, (0, 0, 255), 40)
    assert blue[:, 2 * width // 3 :].sum() > 20


def test_view_opens_at_the_generation_asked_for(tiny_store, tmp_path):
    # coverage grows each generation: the grid (right-hand column) shows more reached cells at
    # the last generation (the default) than after the first, where it shows some
    size = ("--window-size", "1200x700")
    first = screenshot(tiny_store, tmp_path / "first.png", "--at", 1, *size)
    last = screenshot(tiny_store, tmp_path / "last.png", *size)
    width = last.shape[1]

    def reached(image):
        return near(image[:, 2 * width // 3 :], (153, 199, 156), 16).sum()

    assert 0 < 1.5 * reached(first) < reached(last)


def test_a_recording_cut_short_is_named_without_waiting_the_whole_timeout(tiny_store, tmp_path):
    import shutil
    import time

    store = tmp_path / "cut"
    shutil.copytree(tiny_store, store)
    rrd = store / "run.rrd"
    rrd.write_bytes(rrd.read_bytes()[: rrd.stat().st_size // 3])  # a file cut short
    start = time.monotonic()
    result = run_taxons("view", store, "--screenshot", tmp_path / "shot.png")
    if result.returncode and "adapter" in result.stderr:
        pytest.skip(f"the viewer cannot draw here: {result.stderr.strip().splitlines()[-1]}")
    assert result.returncode != 0
    assert "cut short" in result.stderr, result.stderr[-2000:]
    assert time.monotonic() - start < 100  # the stall is seen, not the 120 s timeout


def cursors(image: np.ndarray, width: int) -> dict[int, float]:
    """The time cursor of each time series panel (the left-hand column): a light grey vertical
    line, the column of each run of over 80 such pixels, by the row the run starts at."""
    left = image[:, : int(width * 0.29)]
    light = (left.min(axis=2) > 150) & ((left.max(axis=2) - left.min(axis=2)) < 30)
    found: dict[int, list[int]] = {}
    for x in range(left.shape[1]):
        column = np.r_[0, light[:, x].astype(int), 0]
        edges = np.flatnonzero(np.diff(column))
        for y0, y1 in zip(edges[::2], edges[1::2], strict=True):
            if y1 - y0 > 80:
                # one panel's cursor is a line two pixels wide; the runs' tops differ by the
                # cursor's head, so runs are matched by the panel band they lie in
                band = next((b for b in found if abs(b - y1) < 30), y1)
                found.setdefault(band, []).append(x)
    return {band: float(np.mean(xs)) for band, xs in sorted(found.items())}


def test_every_time_series_panel_spans_the_run_s_budget_with_the_cursor_at_one_x(tmp_path):
    # the loss starts at the first training (generation 1) and surprise at its first use:
    # each panel had fitted its own data, so the cursor stood at a different x in each
    if not vulkan_available():
        pytest.skip("no Vulkan driver here (apt install mesa-vulkan-drivers)")
    job = tmp_path / "job.toml"
    job.write_text(TINY_JOB.replace("generations = 4", "generations = 16"))
    store = tmp_path / "store"
    done = run_taxons("start", job, "--store", store, "--quiet", "--workers", 1)
    assert done.returncode == 0, done.stderr
    image = screenshot(store, tmp_path / "shot.png", "--at", 9)
    found = cursors(image, image.shape[1])
    assert len(found) == 6, found  # coverage, archive, loss, novelty, surprise, metric
    xs = list(found.values())
    # the panels' plots begin after their y labels, whose widths differ (the loss's "0.033"
    # against the coverage's "1": 13 pixels here); before, surprise's panel began at its
    # first use (generation 4) and put the cursor some 100 pixels to the left
    assert max(xs) - min(xs) <= 16, found
    # generation 8 of 0-15: a little past the middle of the column's plots
    assert 0.45 < np.mean(xs) / (0.29 * image.shape[1]) < 0.65, found


def test_view_at_a_generation_between_snapshots_says_what_the_world_panels_show(
    tiny_store, tmp_path
):
    out = tmp_path / "at.png"
    result = run_taxons("view", tiny_store, "--at", 3, "--screenshot", out)
    if result.returncode and "adapter" in result.stderr:
        pytest.skip(f"the viewer cannot draw here: {result.stderr.strip().splitlines()[-1]}")
    assert result.returncode == 0 and out.exists(), result.stderr[-2000:]
    assert result.stderr.strip() == (
        "note: the repertoire, the outcome space, the code spread, the frames and the coverage "
        "grid show generation 0 (#0): they are logged every 10 generations and at the last; "
        "the time series show #2 (--at 1 shows every panel at #0)"
    )
