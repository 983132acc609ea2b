"""``taxons view``: a run's recordings opened in a rerun viewer where the run ended (or at any
generation), laid out by this version's blueprint, in a window or headless into a screenshot."""

from __future__ import annotations

import os
import shutil
import sys
from pathlib import Path

import numpy as np

from taxons.envs.extras import ground_truth_axes
from taxons.io.recording import (
    blueprint,
    import_rerun,
    known_bounds,
    recordings_of,
    snapshot_shown,
)
from taxons.util.fds import quiet_output

__all__ = ["STALLED_LOAD", "ViewerError", "show", "show_store"]

#: seconds a viewer's loading may stand still short of the generation asked before the
#: recordings are taken as cut short
STALLED_LOAD = 15.0


class ViewerError(RuntimeError):
    """The viewer could not be started or could not show the recording (one line, for the CLI)."""


def show_store(
    store_dir: Path,
    *,
    at: int | None = None,
    screenshot: Path | None = None,
    window: tuple[int, int] = (2400, 1300),
) -> tuple[str, int]:
    """:func:`show` for the run in ``store_dir``, after ``at`` generations (default: all it
    has), with the environment, bounds and run id its store records.

    Returns:
        The viewer's address, the generations shown (the time series') and the generation
        whose snapshot the world panels show (:func:`snapshot_shown`).

    Raises:
        StoreError: not a readable store.
        ValueError: nothing to show (no recording, no generation, ``at`` beyond the store),
            or no directory for the screenshot; nothing has started.
        ViewerError: the viewer did not start or show the recording.
    """
    from taxons.io.store import Store

    if screenshot is not None and not screenshot.parent.is_dir():
        raise ValueError(f"{screenshot}: no such directory {screenshot.parent}")
    with Store.open(store_dir) as store:
        environment = store.identity["environment"]
        bounds = store.bounds
        run_id = store.run_id
        done = len(store.history()["generation"])
        budget = store.job.generations
    if not recordings_of(store_dir):
        raise ValueError(f"{store_dir}: no recording (run*.rrd) to show")
    if done == 0:
        raise ValueError(f"{store_dir}: no generation recorded yet")
    if at is not None and at > done:
        raise ValueError(f"{store_dir}: --at {at}: the store has {done} generations")
    generations = at or done
    address = show(
        store_dir,
        environment=environment,
        bounds=bounds,
        run_id=run_id,
        generation=generations - 1,
        screenshot=screenshot,
        window=window,
        budget=budget,
    )
    return address, generations, snapshot_shown(generations - 1, budget)


def _has_display() -> bool:
    """Whether a window can open here: always on macOS and Windows, with an X or Wayland
    display elsewhere."""
    if sys.platform in ("darwin", "win32"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def show(
    store: Path,
    *,
    environment: str,
    bounds: np.ndarray | None,
    run_id: str,
    generation: int,
    screenshot: Path | None = None,
    window: tuple[int, int] = (2400, 1300),
    timeout: float = 120.0,
    budget: int | None = None,
) -> str:
    """Opens every recording of ``store`` as one recording in a rerun viewer, laid out by this
    version's blueprint (a recording keeps the blueprint of the version that wrote it), with the
    time cursor paused at ``generation``.

    A recording opened plainly starts at generation 0 and plays, so a first look at a finished
    run shows an almost empty archive; this opens it where the run ended (or anywhere).

    Args:
        store: the run's directory, holding ``run*.rrd``.
        environment, bounds: the run's environment and its ground truth's bounds, None or NaN
            where it has none (the blueprint's views are fitted to them).
        run_id: the store's run id, which is the recording id of every one of its files.
        generation: where the time cursor stops (0-based, as the timeline counts).
        screenshot: if given, a headless viewer draws the window and writes this PNG, then
            quits; otherwise a viewer window opens and outlives this call.
        window: the window's size in logical points.
        timeout: seconds to wait for the recordings to load up to ``generation``.
        budget: the run's generations: the time series panels span 0 to it (None: their data).

    Returns:
        The viewer's address (``rerun+http://127.0.0.1:PORT/proxy``).

    Raises:
        ViewerError: no recording, no viewer, a viewer that cannot draw here (no graphics
            adapter), or recordings that do not reach ``generation`` within ``timeout``.
    """
    import time

    files = recordings_of(store)
    if not files:
        raise ViewerError(f"{store}: no recording (run*.rrd) to show")
    if screenshot is None and not _has_display():
        # the viewer's own failure here is "transport error", which names no cause
        raise ViewerError(
            "no display to open the viewer's window on (DISPLAY and WAYLAND_DISPLAY are "
            f"unset): 'taxons view {store} --screenshot FILE.png' draws it headless, or copy "
            f"{store}/run*.rrd to a machine with a display and open them with 'rerun'"
        )
    viewer = _spawn(headless=screenshot is not None, window=window)
    try:
        try:
            viewer.open([str(f) for f in files])
        except ConnectionError as exc:
            raise ViewerError(f"the rerun viewer did not start: {exc}") from None
        deadline = time.monotonic() + timeout
        recording = _loaded(viewer, store, run_id, generation, deadline, timeout)
        _send_blueprint(viewer, recording, environment, bounds, run_id, budget)
        viewer.set_location(recording.location)
        viewer.set_time("generation", sequence=generation, play_state="paused")
        if screenshot is not None:
            _settled_screenshot(viewer, Path(screenshot).resolve(), deadline)
        return viewer.url
    except TimeoutError as exc:
        raise ViewerError(
            f"{store}: the rerun viewer did not answer within {timeout:.0f} s ({exc}); on a "
            "busy machine, try again"
        ) from None
    finally:
        if screenshot is not None:
            viewer.quit()


def _loaded(viewer, store: Path, run_id: str, generation: int, deadline: float, timeout: float):
    """The viewer's recording of ``run_id`` once it has loaded up to ``generation``.

    Raises:
        ViewerError: the recordings stop short of it (their loading stood still for
            :data:`STALLED_LOAD` seconds), or ``deadline`` passed.
    """
    import time

    recording = None
    # the furthest generation loaded so far, and since when: a recording cut short (a
    # truncated file) stops short of the store, and waiting on would wait the whole timeout
    furthest, since = -1, None
    while recording is None:
        for r in viewer.get_state().recordings:
            if not r.location.endswith(f"recording_id={run_id}"):
                continue
            since = since if since is not None else time.monotonic()
            ends = [t.end for t in r.timelines if t.name == "generation" and t.end is not None]
            if ends and ends[0] > furthest:
                furthest, since = ends[0], time.monotonic()
            if ends and ends[0] >= generation:
                recording = r
        if recording is None:
            now = time.monotonic()
            if since is not None and now - since > STALLED_LOAD:
                held = f"generations up to {furthest + 1}" if furthest >= 0 else "no generation"
                at = f"; --at {furthest + 1} shows what they hold" if furthest >= 0 else ""
                raise ViewerError(
                    f"{store}: its recordings hold {held} of the {generation + 1} asked "
                    f"(a recording cut short?){at}"
                )
            if now > deadline:
                raise ViewerError(
                    f"{store}: the recordings did not reach generation {generation} "
                    f"within {timeout:.0f} s"
                )
            time.sleep(0.25)
    return recording


def _send_blueprint(viewer, recording, environment: str, bounds, run_id: str, budget) -> None:
    """Lays the loaded recording out by this version's blueprint."""
    rr = import_rerun()
    # a file opened in the viewer joins a dataset of its own, whose id stands in for the
    # application id; a blueprint sent under that id is the one the recording takes
    application = recording.location.split("app_id=")[1].split("&")[0]
    units, y_down = ground_truth_axes(environment)
    stream = rr.RecordingStream(application, recording_id=run_id)
    stream.set_sinks(rr.GrpcSink(viewer.url))
    layout = blueprint(known_bounds(bounds), y_down, budget, units)
    stream.send_blueprint(layout, make_active=True, make_default=True)
    stream.flush()
    stream.disconnect()


def _spawn(*, headless: bool, window: tuple[int, int]):
    """A rerun viewer, headless or in a window that outlives this process.

    Raises:
        ViewerError: it did not start.
    """
    rr = import_rerun()
    executable = _viewer_executable()
    port = _free_port()
    width, height = window
    try:
        with quiet_output():  # the viewer's own log lines go where its output goes
            return rr.Viewer.spawn(
                headless=headless,
                port=port,
                hide_welcome_screen=True,
                detach_process=not headless,
                executable_path=executable,
                extra_args=["--window-size", f"{width}x{height}"],
            )
    except (RuntimeError, OSError) as exc:
        raise ViewerError(f"the rerun viewer did not start: {str(exc).splitlines()[0]}") from None


def _settled_screenshot(viewer, path: Path, deadline: float) -> None:
    """Screenshots until two in a row are the same picture: the viewer draws what it has
    loaded, and a view's data can arrive a few frames after the cursor moved."""
    import time

    from PIL import Image

    previous = None
    while True:
        try:
            viewer.save_screenshot(str(path))
        except TimeoutError:
            # a viewer on a loaded machine misses the call's own deadline: ask again, within
            # this one
            if time.monotonic() > deadline:
                raise
            continue
        with Image.open(path) as image:
            pixels = np.asarray(image.convert("RGB"))
        if previous is not None and np.array_equal(pixels, previous):
            return
        if time.monotonic() > deadline:
            return
        previous = pixels
        time.sleep(1.0)


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _viewer_executable() -> str:
    # the viewer that ships with this environment's rerun-sdk, whatever PATH holds
    import sys

    beside = Path(sys.executable).with_name("rerun")
    found = str(beside) if beside.exists() else shutil.which("rerun")
    if found is None:
        raise ViewerError("no rerun viewer found (it ships with rerun-sdk: pip install rerun-sdk)")
    return found
