"""The crash tests' hook: a process kills itself at a named point when told to.

Below everything that writes (the store, the checkpoint, the autoencoder's training), so that
each can mark its vulnerable moments without importing the others.
"""

from __future__ import annotations

import os
import signal

__all__ = ["fault_point"]


def fault_point(name: str, index: int) -> None:
    """Kills this process (SIGKILL) at a named point when TAXONS_FAULT is "name:index".

    A hook for the crash tests: it lets them kill a run in the middle of a store write or a
    training, moments a kill at a random time hits only rarely. Points: ``store-latents``,
    ``store-rows`` and ``checkpoint`` (index: the generation), ``training`` (index: the number
    of trainings before this one).
    """
    if os.environ.get("TAXONS_FAULT") == f"{name}:{index}":
        os.kill(os.getpid(), signal.SIGKILL)
