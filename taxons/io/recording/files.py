"""A run's recording files: where they go, how rerun is imported, how a write is made sure of,
and how a recording cut short by a kill gets its footer."""

from __future__ import annotations

import errno
import os
import re
import shutil
from pathlib import Path

__all__ = [
    "APPLICATION_ID",
    "finalise_recordings",
    "flush_recording",
    "import_rerun",
    "recording_path",
    "recordings_of",
]

APPLICATION_ID = "taxons"
# rerun's file writer reports a failed write (a full disk) from its own thread, in two or
# three log lines of its own, and then stops; the Recorder finds that out at its next flush
# and raises it as one OSError, which the CLI reports in one line with what to do
RERUN_LOG_FILTER = "warn,re_log_encoding::rrd=off,re_sdk::recording_stream=off"

FLUSH_TIMEOUT = 30.0  # seconds; see Recorder.flush


def import_rerun():
    """``import rerun``, with rerun's own file-sink log lines off unless ``RUST_LOG`` is set.

    rerun reads ``RUST_LOG`` once, when its bindings load, so this must run before anything
    else imports rerun in the process.
    """
    os.environ.setdefault("RUST_LOG", RERUN_LOG_FILTER)
    import rerun

    return rerun


def recording_path(store: Path) -> Path:
    """The next recording file of ``store``: ``run.rrd``, then ``run-2.rrd``, ..."""
    path, k = store / "run.rrd", 1
    while path.exists():
        k += 1
        path = store / f"run-{k}.rrd"
    return path


def recordings_of(store: Path) -> list[Path]:
    """``store``'s recording files in the order they were written: ``run.rrd``, ``run-2.rrd``,
    ... (numerically, so ``run-10.rrd`` comes after ``run-9.rrd``)."""
    numbered = {}
    for path in store.glob("run*.rrd"):
        match = re.fullmatch(r"run(?:-([0-9]+))?", path.stem)
        if match:
            numbered[path] = int(match[1] or 1)
    return sorted(numbered, key=numbered.get)


# the last bytes of a finished .rrd: rerun writes this footer (its index) when a file sink
# closes; a process killed before that leaves a file that the viewer and `rrd print` read but
# `rrd verify` rejects ("Missing RRD footer")
RRD_FOOTER_MAGIC = b"RRF2FOOT"


def finalise_recordings(store: Path) -> list[Path]:
    """Gives every ``run*.rrd`` of ``store`` that has no footer one, in place.

    A SIGKILL leaves the recording without the footer that rerun writes on close, and nothing
    can write it then. So ``taxons resume`` calls this before it records on: ``rerun rrd
    merge`` reads the unfinished file (everything up to the last whole message), writes a
    finished copy beside it, and the copy replaces it. The recording id stays, so the files
    still open as one recording.

    Returns:
        The files finalised. One that rerun cannot read is left as it was (and not returned).
    """
    import subprocess
    import sys

    finalised = []
    for path in recordings_of(store):
        with path.open("rb") as f:
            f.seek(max(0, path.stat().st_size - 16))
            if RRD_FOOTER_MAGIC in f.read():
                continue
        partial = path.with_name(path.name + ".finalising")
        done = subprocess.run(
            [
                sys.executable,
                "-m",
                "rerun",
                "rrd",
                "merge",
                "--continue-on-error",
                str(path),
                "-o",
                str(partial),
            ],
            capture_output=True,
            env={**os.environ, "RUST_LOG": "error"},
        )
        if done.returncode or not partial.exists():
            partial.unlink(missing_ok=True)
            continue
        os.replace(partial, path)
        finalised.append(path)
    return finalised


def flush_recording(stream, path: Path) -> None:
    """Waits until ``path`` holds everything ``stream`` logged; see :meth:`Recorder.flush`.

    Raises:
        OSError: rerun's file writer for ``path`` has stopped (``ENOSPC`` when its disk is full).
    """
    try:
        # a bound on the wait, which by default is for ever: when the disk fills, rerun 0.46
        # sometimes waits for ever on its stopped writer (2 of 3 processes in a test) where
        # it most often says at once that the writer stopped; a few kB reach a working disk
        # within seconds
        stream.flush(timeout_sec=FLUSH_TIMEOUT)
    except RuntimeError as exc:
        # rerun says only that its writer stopped, not why; a full disk is the usual cause
        # ("Flush timed out" or "File-writer thread shut down prematurely")
        if shutil.disk_usage(path.parent).free < 1 << 20:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path)) from exc
        raise OSError(f"writing the recording {path} failed: {exc}") from exc
