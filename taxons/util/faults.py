"""The crash tests' hook: a process kills itself at a named point when told to.

Below everything that writes (the store, the checkpoint, the autoencoder's training), so that
each can mark its vulnerable moments without importing the others.
"""

from __future__ import annotations

import os
import signal

__all__ = ["fault_point", "fill_disk"]

_SENT: set[str] = set()


def fault_point(name: str, index: int) -> None:
    """Kills this process (SIGKILL) at a named point when TAXONS_FAULT is "name:index".

    A hook for the crash tests: it lets them kill a run in the middle of a store write or a
    training, moments a kill at a random time hits only rarely. Points: ``store-latents``,
    ``store-rows`` and ``checkpoint`` (index: the generation), ``training`` (index: the number
    of trainings before this one). ``fill@POINT:INDEX`` fills the disk there instead of
    killing (:func:`fill_disk`); ``int@POINT:INDEX`` sends the process a SIGINT there, a
    Ctrl-C that lands at that moment.
    """
    fault = os.environ.get("TAXONS_FAULT")
    if fault == f"{name}:{index}":
        os.kill(os.getpid(), signal.SIGKILL)
    elif fault == f"fill@{name}:{index}":
        fill_disk(os.environ["TAXONS_FILL"])
    elif fault == f"int@{name}:{index}" and fault not in _SENT:
        _SENT.add(fault)  # once: a point met again (a training's next epoch) sends no more
        os.kill(os.getpid(), signal.SIGINT)


def fill_disk(path: str) -> None:
    """Writes zeros to ``path`` until its file system is full: another program taking the
    last of the space at the worst moment (TAXONS_FAULT "fill@name:index", TAXONS_FILL the
    file to write)."""
    block = bytes(1 << 16)
    with open(path, "ab") as f:
        try:
            while True:
                f.write(block)
                f.flush()
        except OSError:
            pass
        # the last partial block: the file system has not a byte left
        for size in (4096, 512, 1):
            try:
                while True:
                    f.write(bytes(size))
                    f.flush()
            except OSError:
                pass
