"""File-descriptor plumbing shared by the simulators and the viewer launcher."""

from __future__ import annotations

import contextlib
import os

__all__ = ["quiet_output"]


@contextlib.contextmanager
def quiet_output():
    """Points file descriptors 1 and 2 at /dev/null for the block: C libraries (pybullet) and
    child processes started inside it (the rerun viewer inherits them) write there, not over
    the CLI's progress bar and JSON."""
    saved = [os.dup(1), os.dup(2)]
    try:
        with open(os.devnull, "w") as devnull:
            os.dup2(devnull.fileno(), 1)
            os.dup2(devnull.fileno(), 2)
            yield
    finally:
        for fd, target in zip(saved, (1, 2), strict=True):
            os.dup2(fd, target)
            os.close(fd)
