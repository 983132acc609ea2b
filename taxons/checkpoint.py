"""Checkpoints: everything the search needs to continue exactly, written atomically.

A store's ``checkpoint/`` directory holds

- ``state.npz``: the generation counter, evaluations, elapsed time, the population, every
  archived latent code, each random generator's state, the number of autoencoder trainings and
  the generation of the last one, and the name of the autoencoder file;
- ``autoencoder-K.pt``: the network's weights and Adam's state after K trainings.

Each file is written to a temporary name, fsync'ed, renamed over the old one and the directory
fsync'ed, so a kill or a power cut leaves either the old or the new file, never a torn one. A
new autoencoder file gets a new name and is written before the state that refers to it; the old
one is deleted only after the new state is in place.

The training buffer (the frames of the generations since the last training) is not here: it
lives in ``archive.h5`` (``/buffer/frames``), written slot by slot as the run goes, in slots the
current checkpoint does not need.
"""

from __future__ import annotations

import io
import json
import os
import signal
import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

__all__ = [
    "CHECKPOINT_DIR",
    "Checkpoint",
    "CheckpointError",
    "MissingCheckpointError",
    "atomic_write",
    "fault_point",
    "load_autoencoder",
    "load_checkpoint",
    "save_autoencoder",
    "save_checkpoint",
]

CHECKPOINT_DIR = "checkpoint"
STATE_FILE = "state.npz"
STATE_VERSION = 1


def fault_point(name: str, index: int) -> None:
    """Kills this process (SIGKILL) at a named point when TAXONS_FAULT is "name:index".

    A hook for the crash tests: it lets them kill a run in the middle of a store write or a
    training, moments a kill at a random time hits only rarely. Points: ``store-latents``,
    ``store-rows`` and ``checkpoint`` (index: the generation), ``training`` (index: the number
    of trainings before this one).
    """
    if os.environ.get("TAXONS_FAULT") == f"{name}:{index}":
        os.kill(os.getpid(), signal.SIGKILL)


class CheckpointError(Exception):
    """A checkpoint that is missing or unreadable; the message names the file."""


class MissingCheckpointError(CheckpointError):
    """No checkpoint at all: the run was stopped before its first one."""


@dataclass(frozen=True)
class Checkpoint:
    """The search's state after ``generation`` complete generations.

    Attributes:
        generation: generations done.
        evaluations: episodes run so far.
        elapsed: seconds of search so far (summed over every session of the run).
        archive_size: rows of the archive that belong to these generations.
        population: float32 (M, P), the population as the next generation will mutate it.
        latents: float32 (archive_size, L), every archived latent code.
        rng: name -> numpy bit generator state.
        trainings: autoencoder trainings so far.
        last_training: generation index of the last training, -1 before the first.
        autoencoder_file: file name in the checkpoint directory with the network's state.
        faults: worker faults so far.
    """

    generation: int
    evaluations: int
    elapsed: float
    archive_size: int
    population: np.ndarray
    latents: np.ndarray
    rng: dict[str, Any]
    trainings: int
    last_training: int
    autoencoder_file: str
    faults: int


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def atomic_write(path: Path, data: bytes) -> None:
    """Writes ``data`` to ``path`` so that ``path`` is always either old or new and whole."""
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    _fsync_dir(path.parent)


def save_checkpoint(directory: Path, checkpoint: Checkpoint) -> None:
    meta = {
        "version": STATE_VERSION,
        "generation": checkpoint.generation,
        "evaluations": checkpoint.evaluations,
        "elapsed": checkpoint.elapsed,
        "archive_size": checkpoint.archive_size,
        "rng": checkpoint.rng,
        "trainings": checkpoint.trainings,
        "last_training": checkpoint.last_training,
        "autoencoder_file": checkpoint.autoencoder_file,
        "faults": checkpoint.faults,
    }
    buf = io.BytesIO()
    np.savez(
        buf,
        meta=np.array(json.dumps(meta)),
        population=checkpoint.population,
        latents=checkpoint.latents,
    )
    directory.mkdir(exist_ok=True)
    atomic_write(directory / STATE_FILE, buf.getvalue())


def load_checkpoint(directory: Path) -> Checkpoint:
    path = directory / STATE_FILE
    if not path.exists():
        raise MissingCheckpointError(f"{path}: no checkpoint")
    try:
        with np.load(path, allow_pickle=False) as data:
            meta = json.loads(str(data["meta"]))
            population, latents = data["population"], data["latents"]
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile, zlib.error) as exc:
        # a truncated or damaged zip: numpy raises whatever its zipfile reader met
        raise CheckpointError(f"{path}: unreadable checkpoint: {exc}") from None
    if meta.get("version") != STATE_VERSION:
        raise CheckpointError(
            f"{path}: checkpoint version {meta.get('version')!r}, this taxons reads {STATE_VERSION}"
        )
    del meta["version"]
    return Checkpoint(population=population, latents=latents, **meta)


def autoencoder_file(trainings: int) -> str:
    return f"autoencoder-{trainings}.pt"


def save_autoencoder(directory: Path, trainings: int, state: dict) -> str:
    """Writes the autoencoder's state after ``trainings`` trainings; returns the file name."""
    buf = io.BytesIO()
    torch.save(state, buf)
    directory.mkdir(exist_ok=True)
    name = autoencoder_file(trainings)
    atomic_write(directory / name, buf.getvalue())
    return name


def load_autoencoder(directory: Path, name: str) -> dict:
    path = directory / name
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except FileNotFoundError:
        raise CheckpointError(f"{path}: the checkpoint's autoencoder file is missing") from None
    except Exception as exc:  # torch raises many kinds on a damaged file
        raise CheckpointError(f"{path}: unreadable autoencoder state: {exc}") from None


def remove_stale_autoencoders(directory: Path, keep: str) -> None:
    """Deletes autoencoder files other than ``keep`` (older trainings, torn temporaries)."""
    for path in directory.glob("autoencoder-*.pt*"):
        if path.name != keep:
            path.unlink(missing_ok=True)
