"""What a user sees: a run's recording opened in the real rerun viewer, screenshotted.

Needs an X server and a Vulkan driver (``Xvfb`` and ``mesa-vulkan-drivers`` on Debian): rerun's
GL backend cannot draw the viewer's R32Float textures, and grabbing an X screen gives black
frames, so the test uses the viewer's own ``--screenshot-to`` on a virtual screen.
"""

import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import TINY_JOB, run_taxons

pytestmark = pytest.mark.slow
pytest.importorskip("rerun")

RERUN = Path(sys.executable).parent / "rerun"


def vulkan_available() -> bool:
    icd = Path("/usr/share/vulkan/icd.d")
    return icd.is_dir() and any(icd.glob("*.json"))


@pytest.fixture(scope="module")
def display():
    if shutil.which("Xvfb") is None:
        pytest.skip("no Xvfb here (apt install xvfb mesa-vulkan-drivers)")
    if not vulkan_available():
        pytest.skip("no Vulkan driver here (apt install mesa-vulkan-drivers)")
    for number in range(90, 100):
        if not Path(f"/tmp/.X11-unix/X{number}").exists():
            break
    server = subprocess.Popen(
        ["Xvfb", f":{number}", "-screen", "0", "2400x1300x24"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    for _ in range(50):
        if Path(f"/tmp/.X11-unix/X{number}").exists():
            break
        time.sleep(0.1)
    yield f":{number}"
    server.terminate()
    server.wait()


def screenshot(display: str, recording: Path, out: Path) -> np.ndarray:
    from PIL import Image

    result = subprocess.run(
        [
            RERUN,
            "--renderer",
            "vulkan",
            "--window-size",
            "2400x1300",
            "--screenshot-to",
            out,
            recording,
        ],
        env={**os.environ, "DISPLAY": display},
        capture_output=True,
        text=True,
        timeout=300,
    )
    if result.returncode and any(
        word in result.stderr for word in ("WGPU", "adapter", "Adapter", "Vulkan", "DISPLAY")
    ):
        # the machine's graphics, not the recording: no usable adapter on this X screen
        pytest.skip(f"the viewer cannot draw here: {result.stderr.strip().splitlines()[-1]}")
    assert result.returncode == 0 and out.exists(), result.stderr[-2000:]
    return np.asarray(Image.open(out).convert("RGB")).astype(int)


def near(image: np.ndarray, colour, tolerance=12) -> np.ndarray:
    return np.abs(image - np.asarray(colour)).max(axis=2) <= tolerance


def test_the_viewer_shows_the_repertoire_and_the_coverage_grid_on_the_map(display, tmp_path):
    job = tmp_path / "tiny.toml"
    job.write_text(TINY_JOB)
    store = tmp_path / "store"
    result = run_taxons("start", job, "--store", store, "--quiet", "--workers", 1)
    assert result.returncode == 0, result.stderr
    image = screenshot(display, store / "run.rrd", tmp_path / "shot.png")
    height, width, _ = image.shape
    # the maze's floor (245 grey) fills much of two views: the repertoire's and the grid's
    floor = near(image, (245, 245, 245), 4)
    assert floor.mean() > 0.01
    # the repertoire's points, coloured by direction (saturated hues), in the middle column
    rgb = image[:, width // 3 : 2 * width // 3]
    saturated = (rgb.max(axis=2) - rgb.min(axis=2)) > 90
    assert saturated.sum() > 20
    # the map is fitted to its view: the floor spans most of the repertoire panel's width
    rows = floor[: height // 2, width // 3 : 2 * width // 3]
    assert rows.sum(axis=1).max() > 0.5 * (width // 3)
    # reached cells: see-through green (40, 170, 60, alpha 170) as the viewer blends it over
    # the floor, so the map is under the grid (over the viewer's black it is far darker), in
    # the right-hand column only
    green = near(image, (153, 199, 156), 16)
    assert green[:, 2 * width // 3 :].sum() > 50 and green[:, : width // 3].sum() == 0
    # the frames and their reconstructions: the robot's blue
    blue = near(image, (0, 0, 255), 40)
    assert blue[:, 2 * width // 3 :].sum() > 20
