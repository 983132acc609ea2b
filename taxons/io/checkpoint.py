"""Checkpoints: everything the search needs to continue exactly, written atomically.

A store's ``checkpoint/`` directory holds

- ``state.npz``: the generation counter, evaluations, elapsed time, the population, every
  archived latent code, each random generator's state, the number of autoencoder trainings and
  the generation of the last one, and the name of the autoencoder file;
- ``autoencoder-K.pt``: the network's weights and Adam's state after K trainings.

Both carry a SHA-256: ``state.npz`` of its own contents (an entry beside them) and of the
autoencoder file it names, so a flipped byte in either is found on load and named (torch's
reader checks no CRC, and a zip's CRC covers only the entries' data).

Each file is written to a temporary name, fsync'ed, renamed over the old one and the directory
fsync'ed, so a kill or a power cut leaves either the old or the new file, never a torn one. A
new autoencoder file gets a new name and is written before the state that refers to it; the old
one is deleted only after the new state is in place.

The training buffer (the frames of the generations since the last training) is not here: it
lives in ``archive.h5`` (``/buffer/frames``), written slot by slot as the run goes, in slots the
current checkpoint does not need.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import re
import zipfile
import zlib
from pathlib import Path

import numpy as np

from taxons.core.records import Checkpoint, autoencoder_file
from taxons.io.space import require_free
from taxons.util.faults import fault_point

__all__ = [
    "CHECKPOINT_DIR",
    "Checkpoint",
    "CheckpointError",
    "MissingCheckpointError",
    "atomic_write",
    "autoencoder_file",
    "checkpoint_bytes",
    "checkpoint_problem",
    "fault_point",
    "file_sha256",
    "load_autoencoder",
    "load_checkpoint",
    "remove_temporaries",
    "save_autoencoder",
    "save_checkpoint",
]

CHECKPOINT_DIR = "checkpoint"
STATE_FILE = "state.npz"
STATE_VERSION = 1
#: bytes beyond a file's own that its write may need (the directory entry, the file system's
#: blocks), and the growth of the state between two checkpoints
FILE_MARGIN = 1 << 16


class CheckpointError(Exception):
    """A checkpoint that is missing or unreadable; the message names the file."""


class MissingCheckpointError(CheckpointError):
    """No checkpoint at all: the run was stopped before its first one."""


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def atomic_write(path: Path, data: bytes) -> None:
    """Writes ``data`` to ``path`` so that ``path`` is always either old or new and whole.

    Raises:
        DiskFullError: too little space for ``data``, found before writing.
        OSError: the write failed; the temporary file is removed (a full disk is not left
            fuller), ``path`` is as it was.
    """
    require_free(path.parent, len(data) + FILE_MARGIN, f"writing {path.name}")
    tmp = path.with_name(path.name + ".tmp")
    try:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    _fsync_dir(path.parent)


def remove_temporaries(directory: Path) -> None:
    """Deletes the temporary files of writes that a kill interrupted (they hold nothing
    that a checkpoint names, and on a full disk they hold the space a resume needs)."""
    if directory.is_dir():
        for path in directory.glob("*.tmp"):
            path.unlink(missing_ok=True)


def checkpoint_bytes(directory: Path) -> int:
    """What the next checkpoint may write, at most: a new state file and a new autoencoder
    file, each as large as the present one (the state grows by a generation's codes, within
    the margin)."""
    sizes = [p.stat().st_size for p in directory.glob("autoencoder-*.pt")]
    state = directory / STATE_FILE
    total = max(sizes, default=0) + (state.stat().st_size if state.exists() else 0)
    return total + 2 * FILE_MARGIN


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
        "autoencoder_sha256": checkpoint.autoencoder_sha256,
    }
    entries = {
        "meta": np.array(json.dumps(meta)),
        "population": np.asarray(checkpoint.population),
        "latents": np.asarray(checkpoint.latents),
    }
    buf = io.BytesIO()
    np.savez(buf, **entries, sha256=np.array(_entries_sha256(entries)))
    directory.mkdir(exist_ok=True)
    atomic_write(directory / STATE_FILE, buf.getvalue())


def load_checkpoint(directory: Path) -> Checkpoint:
    path = directory / STATE_FILE
    if not path.exists():
        raise MissingCheckpointError(f"{path}: no checkpoint")
    try:
        with np.load(path, allow_pickle=False) as data:
            entries = {name: data[name] for name in ("meta", "population", "latents")}
            recorded = str(data["sha256"]) if "sha256" in data.files else None
        meta = json.loads(str(entries["meta"]))
    except (
        OSError,
        ValueError,
        KeyError,
        EOFError,
        NotImplementedError,
        zipfile.BadZipFile,
        zlib.error,
    ) as exc:
        # a truncated or damaged zip: numpy raises whatever its zipfile reader met
        raise CheckpointError(f"{path}: unreadable checkpoint: {exc}") from None
    if recorded is not None and recorded != _entries_sha256(entries):
        raise CheckpointError(f"{path}: damaged: its contents do not match their SHA-256")
    population, latents = entries["population"], entries["latents"]
    if not isinstance(meta, dict):
        raise CheckpointError(f"{path}: damaged: its meta entry is not an object")
    if meta.get("version") != STATE_VERSION:
        raise CheckpointError(
            f"{path}: checkpoint version {meta.get('version')!r}, this taxons reads {STATE_VERSION}"
        )
    del meta["version"]
    meta.setdefault("autoencoder_sha256", "")  # absent from checkpoints before the digests
    _check_fields(path, meta, population, latents)
    return Checkpoint(population=population, latents=latents, **meta)


#: each meta field's type and least value (a state written by any version, or crafted, is
#: checked whole before a resume writes anything)
_META = {
    "generation": (int, 0),
    "evaluations": (int, 0),
    "elapsed": (float, 0.0),
    "archive_size": (int, 0),
    "rng": (dict, None),
    "trainings": (int, 0),
    "last_training": (int, -1),
    "autoencoder_file": (str, None),
    "faults": (int, 0),
    "autoencoder_sha256": (str, None),
}
_RNG_STREAMS = ("mutation", "metric", "training", "random")


def _check_fields(path: Path, meta: dict, population: np.ndarray, latents: np.ndarray) -> None:
    """Every field of a loaded state: its type, range and shape, and the agreement between
    them. What depends on the job (the population's and codes' widths) is checked by the
    resume (:func:`taxons.run.session.resume_run`).

    Raises:
        CheckpointError: naming the file and the first bad field.
    """

    def bad(name: str, why: str) -> CheckpointError:
        return CheckpointError(f"{path}: damaged: {name} {why}")

    unknown = sorted(set(meta) - set(_META))
    if unknown:
        raise bad(unknown[0], "is not a checkpoint field")
    for name, (kind, least) in _META.items():
        if name not in meta:
            raise bad(name, "is missing")
        value = meta[name]
        ok = isinstance(value, kind) and not isinstance(value, bool)
        if kind is float:
            ok = isinstance(value, (int, float)) and not isinstance(value, bool)
            ok = ok and np.isfinite(value)
        if not ok:
            raise bad(
                name, f"is {value!r}, expected {'a number' if kind is float else kind.__name__}"
            )
        if least is not None and value < least:
            raise bad(name, f"is {value!r}, below {least}")
    if meta["last_training"] >= meta["generation"] and meta["generation"] > 0:
        raise bad("last_training", f"{meta['last_training']} is not before the generation")
    if not re.fullmatch(r"autoencoder-\d+\.pt", meta["autoencoder_file"]):
        raise bad(
            "autoencoder_file", f"{meta['autoencoder_file']!r} is not an autoencoder file name"
        )
    if not re.fullmatch(r"(|[0-9a-f]{64})", meta["autoencoder_sha256"]):
        raise bad("autoencoder_sha256", "is not a SHA-256")
    for name, state in meta["rng"].items():
        if name not in _RNG_STREAMS:
            raise bad("rng", f"names an unknown stream {name!r}")
        try:
            np.random.default_rng().bit_generator.state = state
        except (TypeError, ValueError, KeyError) as exc:
            raise bad("rng", f"{name}: not a generator state ({exc})") from None
    for name, array in (("population", population), ("latents", latents)):
        if array.dtype != np.float32 or array.ndim != 2:
            raise bad(name, f"is {array.dtype} {array.shape}, expected a 2-D float32 array")
    if not np.isfinite(population).all():
        raise bad("population", "is not finite")
    if latents.shape[0] != meta["archive_size"]:
        raise bad(
            "latents", f"has {latents.shape[0]} rows, archive_size says {meta['archive_size']}"
        )


def _entries_sha256(entries: dict[str, np.ndarray]) -> str:
    """SHA-256 of the state's entries: each one's name, dtype, shape and bytes, in order."""
    digest = hashlib.sha256()
    for name, array in entries.items():
        array = np.ascontiguousarray(array)
        digest.update(f"{name}:{array.dtype.str}:{array.shape}:".encode())
        digest.update(array.tobytes())
    return digest.hexdigest()


def file_sha256(path: Path) -> str:
    """SHA-256 (hex) of the file at ``path``."""
    with open(path, "rb") as f:
        return hashlib.file_digest(f, "sha256").hexdigest()


def save_autoencoder(directory: Path, trainings: int, state: dict) -> tuple[str, str]:
    """Writes the autoencoder's state after ``trainings`` trainings; returns the file name and
    the SHA-256 of what it wrote (for the checkpoint that will name it)."""
    import torch  # here, not at the top: the store and `taxons status` need no torch

    buf = io.BytesIO()
    torch.save(state, buf)
    directory.mkdir(exist_ok=True)
    name = autoencoder_file(trainings)
    data = buf.getvalue()
    atomic_write(directory / name, data)
    return name, hashlib.sha256(data).hexdigest()


def _autoencoder_bytes(path: Path, sha256: str) -> bytes:
    """The autoencoder file's bytes, checked against ``sha256`` where one was recorded.

    Raises:
        CheckpointError: the file is missing, unreadable or not the bytes recorded.
    """
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise CheckpointError(f"{path}: the checkpoint's autoencoder file is missing") from None
    except OSError as exc:
        raise CheckpointError(f"{path}: unreadable autoencoder state: {exc}") from None
    if sha256 and hashlib.sha256(data).hexdigest() != sha256:
        raise CheckpointError(
            f"{path}: damaged: its SHA-256 is not the one its checkpoint recorded"
        )
    return data


def load_autoencoder(directory: Path, name: str, sha256: str = "") -> dict:
    """The autoencoder state in ``directory / name``, checked against ``sha256`` where the
    checkpoint recorded one.

    Raises:
        CheckpointError: the file is missing, damaged (not the bytes the checkpoint
            recorded) or unreadable.
    """
    import torch

    path = directory / name
    data = _autoencoder_bytes(path, sha256)
    try:
        return torch.load(io.BytesIO(data), map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many kinds on a damaged file
        # their first line: torch goes on for lines, suggesting weights_only=False, which
        # would run whatever pickle the file holds
        first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        raise CheckpointError(f"{path}: unreadable autoencoder state: {first}") from None


def checkpoint_problem(directory: Path) -> str | None:
    """What is wrong with the checkpoint in ``directory``, in one line, or None: a state that
    does not load or match its SHA-256, or an autoencoder file missing or not the one it
    names. A store with no checkpoint yet has no problem here."""
    try:
        checkpoint = load_checkpoint(directory)
        _autoencoder_bytes(directory / checkpoint.autoencoder_file, checkpoint.autoencoder_sha256)
    except MissingCheckpointError:
        return None
    except CheckpointError as exc:
        return str(exc)
    return None


def remove_stale_autoencoders(directory: Path, keep: str) -> None:
    """Deletes autoencoder files other than ``keep`` (older trainings, torn temporaries)."""
    for path in directory.glob("autoencoder-*.pt*"):
        if path.name != keep:
            path.unlink(missing_ok=True)
