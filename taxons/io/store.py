"""The run store: a directory holding ``archive.h5``, the repertoire and the run's history.

Schema of ``archive.h5`` (format version 1), N archived policies, G generations done:

``/archive`` (one row per archived policy, in the order they were archived)
    ``params`` float32 (N, P), ``frames`` uint8 (N, 64, 64, 3), ``latents`` float32 (N, L)
    (the outcome descriptors: for the autoencoder methods the current autoencoder's code of
    each frame, rewritten after every training; for ``ns`` the (x, y), L = 2; for ``pns`` the
    parameters, L = P; for ``rns`` the random 10-D draw; for ``rs`` NaN, L = 1),
    ``positions`` float32 (N, 2) (ground truth, never seen by the search but ``ns``; NaN for an
    environment without one), ``generation`` int32 (N,), ``score`` float32 (N,) (the novelty,
    surprise or random score the policy was selected with), ``metric`` int8 (N,) (0 novelty,
    1 surprise, 2 random).
``/history`` (one row per generation)
    ``generation`` int32, ``coverage`` float64 (percent), ``archive_size`` int64, ``metric``
    int8, ``evaluations`` int64 (so far), ``ae_loss`` float64 (last epoch's mean loss when the
    autoencoder trained that generation, else NaN), ``wall_time`` float64 (seconds of search
    since the run started, summed over resumed sessions), ``faults`` int64 (worker faults
    recovered in that generation), and the split of the generation's time: ``time_evaluate``,
    ``time_autoencoder``, ``time_novelty``, ``time_store``, ``time_checkpoint`` float64
    (seconds).
``/buffer/frames`` uint8 (2 I, M, 64, 64, 3)
    the autoencoder's training buffer, generation g in slot g mod 2I, so that a resumed run
    finds the frames of every generation since the last training.
root attributes
    ``job`` (the job as TOML), ``version`` (the package's), ``format_version``, ``seed``,
    ``environment``, ``method``, ``param_count``, ``bounds``, ``metric_names``, ``run_id`` (a
    UUID made at creation; every rerun recording of the run uses it).

Every dataset carries HDF5's Fletcher-32 checksums (one per chunk), so a flipped bit in the
data fails the read that meets it (:class:`StoreError`) instead of passing as a value;
``taxons verify`` reads every chunk.

Generations are written whole: archive rows and buffer slot first, the history row last
(its ``generation`` column last of all, so that its length counts complete generations and
``history/archive_size`` of the last one counts their archive rows), flushed and fsync'ed,
then the checkpoint (``taxons.io.checkpoint``). The file is in HDF5's SWMR
mode while a run writes it, so readers see a consistent file at every moment, and so does a
resumed run after a kill: it truncates everything past the checkpoint.

A run holds an exclusive ``fcntl`` lock on ``STORE/lock``; the kernel drops it when the process
dies, so a killed run never blocks ``taxons resume``.
"""

from __future__ import annotations

import ctypes
import errno
import fcntl
import hashlib
import json
import os
import re
import shutil
import time
import uuid
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np

from taxons import __version__
from taxons.core.job import Job, parse_job
from taxons.core.methods import METRIC_NAMES
from taxons.core.records import HISTORY_FIELDS, GenerationRecord
from taxons.envs.environment import FRAME_SHAPE
from taxons.io.checkpoint import CHECKPOINT_DIR, checkpoint_bytes, remove_temporaries
from taxons.io.space import DiskFullError, require_free, reserve
from taxons.util.faults import fault_point

__all__ = [
    "ARCHIVE_FIELDS",
    "ARCHIVE_FILE",
    "FORMAT_VERSION",
    "LIBVER_BOUNDS",
    "HISTORY_FIELDS",
    "GenerationRecord",
    "Store",
    "StoreError",
    "StoreLock",
    "StoreSchema",
    "stores_under",
    "is_store",
]

ARCHIVE_FILE = "archive.h5"
#: the store's format: 2 holds the datasets of 1 within HDF5 1.10's file format, so that HDF5
#: 1.10 and later (its tools, and the languages built on it) read it; 1 was written with
#: h5py's ``libver="latest"``, whose formats under HDF5 2.0 no earlier library reads
FORMAT_VERSION = 2
#: the formats this taxons reads, resumes and verifies, each with the HDF5 format bounds its
#: writers use (SWMR needs 1.10's at least), so that a resumed store keeps its own
LIBVER_BOUNDS = {1: "latest", 2: ("v110", "v110")}
#: bytes a write may add to HDF5's metadata (object headers, chunk indices), at most
METADATA_BOUND = 1 << 20

ARCHIVE_FIELDS = ("params", "frames", "latents", "positions", "generation", "score", "metric")


class StoreError(Exception):
    """A store that is missing, not a store, or cannot be used; the message says which."""


@dataclass(frozen=True)
class StoreSchema:
    """What a new store is sized by, and what it records about its run.

    The store sizes nothing from a job or a method: the session turns its job into one of
    these (:func:`taxons.run.session.store_schema`); the job's text is kept only to be read back.

    Attributes:
        param_count: parameters of a policy (``archive/params``' width).
        descriptor_dim: width of an outcome descriptor (``archive/latents``).
        population: policies a generation evaluates (a training-buffer slot's rows).
        buffer_slots: generations of frames the training buffer holds.
        bounds: ((x0, x1), (y0, y1)) of the ground truth; None where there is none.
        job_text: the run's job as TOML, kept for ``resume`` and readers.
        seed, environment, method: the run's facts, as attributes readers filter by.
    """

    param_count: int
    descriptor_dim: int
    population: int
    buffer_slots: int
    bounds: np.ndarray | None
    job_text: str
    seed: int
    environment: str
    method: str


#: what each dataset holds, written into its ``description`` and ``units`` attributes so a
#: store explains itself to h5py, HDFView or h5dump without docs/store.md
DATASET_ATTRIBUTES: dict[str, tuple[str, str]] = {
    "archive/params": ("each archived policy's parameters, in archive order", "genes"),
    "archive/frames": ("each archived policy's final frame, (row, 64, 64, RGB)", "0-255"),
    "archive/latents": (
        "outcome descriptors: the current autoencoder's code of each frame (autoencoder "
        "methods, rewritten after every training), (x, y) for ns, the parameters for pns",
        "code units",
    ),
    "archive/positions": (
        "ground-truth final (x, y), never seen by the search but ns; NaN without one",
        "world units (maze: 600 x 600, y down; ant and kuka: m)",
    ),
    "archive/generation": ("generation the policy was archived in, from 0", "generation"),
    "archive/score": ("the novelty, surprise or random score it was selected with", "score"),
    "archive/metric": ("the metric it was selected with (attrs metric_names)", "index"),
    "history/generation": ("0, 1, ...: its length counts complete generations", "generation"),
    "history/coverage": ("share of the coverage grid's cells holding an archived position", "%"),
    "history/archive_size": ("archived policies after the generation", "policies"),
    "history/metric": ("the metric the generation selected with", "index"),
    "history/evaluations": ("episodes run so far", "episodes"),
    "history/ae_loss": ("last epoch's mean reconstruction loss when trained, else NaN", "MSE"),
    "history/wall_time": ("search time since the run started, over every session", "s"),
    "history/time_evaluate": ("time evaluating the population", "s"),
    "history/time_autoencoder": ("time describing frames, training and re-encoding", "s"),
    "history/time_novelty": ("time on novelty, the metric choice and selection", "s"),
    "history/time_store": ("time writing, flushing and fsync'ing the generation", "s"),
    "history/time_checkpoint": ("time writing the checkpoint after it", "s"),
    "history/faults": ("worker faults recovered during the generation", "faults"),
    "buffer/frames": (
        "the autoencoder's training buffer: generation g's frames in slot g mod 2I",
        "0-255",
    ),
}

LOCK_FILE = "lock"


def is_store(path: str | Path) -> bool:
    """Whether ``path`` is a run's store directory (it holds an archive file, whatever state
    that file is in: opening it says whether it is whole)."""
    return (Path(path) / ARCHIVE_FILE).is_file()


def stores_under(root: str | Path) -> list[Path]:
    """``root`` itself where it is a store, else every store under it (a campaign's, say),
    sorted; empty where there is none."""
    root = Path(root)
    if is_store(root):
        return [root]
    return sorted(p.parent for p in root.rglob(ARCHIVE_FILE) if p.is_file())


def writable(path: Path) -> bool:
    """Whether ``path`` may be written: on a writable file system, and with a write bit set
    (root passes ``os.access`` whatever the mode, but a user who made a store read-only
    means it)."""
    if os.statvfs(path).f_flag & os.ST_RDONLY:
        return False
    return os.access(path, os.W_OK) and bool(path.stat().st_mode & 0o222)


class StoreLock:
    """An exclusive lock on a store directory, held while a run writes it."""

    def __init__(self, path: Path):
        self.path = path
        self._fd: int | None = None

    def acquire(self) -> None:
        """Takes the lock.

        Raises:
            StoreError: another live process holds it.
        """
        lock = self.path / LOCK_FILE
        fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            holder = os.pread(fd, 64, 0).decode(errors="replace").strip() or "another process"
            os.close(fd)
            if exc.errno in (errno.EAGAIN, errno.EACCES):
                raise StoreError(
                    f"{self.path}: in use by a running taxons (pid {holder}); "
                    "wait for it or stop it first"
                ) from None
            raise
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        self._fd = fd

    def release(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None

    @staticmethod
    def check_free(path: Path) -> None:
        """Raises :class:`StoreError` when a live process holds the lock of the store at
        ``path``; does nothing where there is no lock file (and creates none)."""
        lock = Path(path) / LOCK_FILE
        try:
            fd = os.open(lock, os.O_RDONLY)
        except OSError:
            return
        try:
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except OSError as exc:
            if exc.errno not in (errno.EAGAIN, errno.EACCES):
                raise
            holder = os.pread(fd, 64, 0).decode(errors="replace").strip() or "another process"
            raise StoreError(
                f"{path}: in use by a running taxons (pid {holder}); wait for it or stop it first"
            ) from None
        finally:
            os.close(fd)


class Store:
    """A run directory and its ``archive.h5``. Use :meth:`create`, :meth:`open` or
    :meth:`reopen`."""

    def __init__(self, path: Path, file: h5py.File, lock: StoreLock | None = None):
        self.path = path
        self.file = file
        self.lock = lock
        # a reader's view: the complete generations when it first looked (see refresh)
        self._view: int | None = None
        # the writer's datasets, looked up once: h5py's path lookups were a tenth of a
        # generation's store write
        self._writing: dict[str, h5py.Dataset] | None = None
        self._bound: int | None = None
        self._latent_row: int | None = None
        #: a write failed: the file must not be flushed or closed again (see append)
        self.broken = False

    def _datasets(self) -> dict[str, h5py.Dataset]:
        if self._writing is None:
            self._writing = _store_datasets(self.file)
        return self._writing

    @classmethod
    def create(
        cls,
        path: str | Path,
        *,
        schema: StoreSchema,
        force: bool = False,
        checksums: bool = True,
        provenance: dict | None = None,
        space: int = 0,
    ) -> Store:
        """Makes a new store at ``path``, its datasets sized by ``schema``.

        ``space``: bytes the run needs beside the store's first generation (its first
        checkpoints); a file system with less free is refused before anything is written.

        ``provenance`` is the first session's record
        (:func:`taxons.util.provenance.session_provenance`), kept as :attr:`provenance`.

        ``checksums=False`` leaves out the datasets' Fletcher-32 checksums; it exists only
        for measuring their cost (``python -m benchmarks.store_checksums``).

        Raises:
            StoreError: ``path`` already holds a store and ``force`` is false, or ``path``
                exists and is not a directory.
        """
        path = Path(path)
        archive = path / ARCHIVE_FILE
        if path.exists() and not path.is_dir():
            raise StoreError(f"{path}: exists and is not a directory")
        if archive.exists() and not force:
            raise StoreError(
                f"{path}: a store is already there; use --force to replace it, "
                f"'taxons resume {path}' to continue it, or 'taxons status {path}' to see it"
            )
        stranger = _not_of_a_store(path) if path.is_dir() else None
        if stranger is not None:
            raise StoreError(
                f"{path}: holds {stranger}, which is not a taxons store's: a run starts only "
                "in an empty or new directory, or (with --force) replaces a store"
            )
        # the empty file, one generation's write at most (two chunks of each dataset), and
        # ``space``, checked where the directory will be, before it is made
        frame = int(np.prod(FRAME_SHAPE))
        first = METADATA_BOUND + 2 * (schema.population + 64) * frame
        first += 2 * 1024 * 4 * (schema.param_count + schema.descriptor_dim + 16)
        existing = next(p for p in (path, *path.parents) if p.exists())
        require_free(existing, first + space, "a new run (its first generation and checkpoints)")
        path.mkdir(parents=True, exist_ok=True)
        if not writable(path):
            raise StoreError(f"{path}: the directory is read-only")
        lock = StoreLock(path)
        lock.acquire()
        try:
            return cls._create_file(
                path, lock, schema=schema, checksums=checksums, provenance=provenance
            )
        except BaseException:
            lock.release()
            raise

    @classmethod
    def _create_file(
        cls,
        path: Path,
        lock: StoreLock,
        *,
        schema: StoreSchema,
        checksums: bool,
        provenance: dict | None,
    ) -> Store:
        # the old checkpoint goes first: it must never sit beside a newer archive; then the
        # old run's recordings and outputs (only a store's own entries are here, see create)
        checkpoints = path / CHECKPOINT_DIR
        if checkpoints.exists():
            for old in checkpoints.iterdir():
                old.unlink()
        archive = path / ARCHIVE_FILE
        archive.unlink(missing_ok=True)
        for old in path.iterdir():
            if old.is_dir() and old.name in _STORE_OUTPUTS:
                shutil.rmtree(old)
            elif re.fullmatch(r"run(-\d+)?\.rrd", old.name):
                old.unlink()
        # built under another name and renamed whole, so archive.h5 is never half made
        partial = path / (ARCHIVE_FILE + ".partial")
        file = h5py.File(partial, "w", libver=LIBVER_BOUNDS[FORMAT_VERSION])
        attrs = file.attrs
        attrs["job"] = schema.job_text
        attrs["version"] = __version__
        attrs["format_version"] = FORMAT_VERSION
        attrs["seed"] = schema.seed
        attrs["environment"] = schema.environment
        attrs["method"] = schema.method
        attrs["param_count"] = schema.param_count
        # NaN bounds: the environment has no ground truth, so there is no coverage
        bounds = schema.bounds
        attrs["bounds"] = bounds if bounds is not None else np.full((2, 2), np.nan)
        attrs["metric_names"] = list(METRIC_NAMES)
        # names the run across sessions, for its recordings (taxons.io.recording)
        attrs["run_id"] = str(uuid.uuid4())
        attrs["provenance"] = json.dumps([provenance] if provenance else [])
        P, L = schema.param_count, schema.descriptor_dim
        arc = file.create_group("archive")
        for name, shape, dtype in (
            ("params", (P,), "float32"),
            ("frames", FRAME_SHAPE, "uint8"),
            ("latents", (L,), "float32"),
            ("positions", (2,), "float32"),
            ("generation", (), "int32"),
            ("score", (), "float32"),
            ("metric", (), "int8"),
        ):
            chunk_rows = 64 if name == "frames" else 1024
            arc.create_dataset(
                name,
                shape=(0, *shape),
                maxshape=(None, *shape),
                dtype=dtype,
                chunks=(chunk_rows, *shape),
                fletcher32=checksums,
            )
        hist = file.create_group("history")
        for name, dtype in HISTORY_FIELDS.items():
            hist.create_dataset(
                name,
                shape=(0,),
                maxshape=(None,),
                dtype=dtype,
                chunks=(1024,),
                fletcher32=checksums,
            )
        slots, m = schema.buffer_slots, schema.population
        file.create_dataset(
            "buffer/frames",
            shape=(slots, m, *FRAME_SHAPE),
            dtype="uint8",
            chunks=(1, m, *FRAME_SHAPE),
            fletcher32=checksums,
        )
        for name, (description, units) in DATASET_ATTRIBUTES.items():
            file[name].attrs["description"] = description
            file[name].attrs["units"] = units
        seal_attributes(file)
        file.flush()
        # single-writer/multiple-reader mode: `taxons status` and user scripts may read the
        # store while the run writes it (no new datasets or attributes after this point)
        file.swmr_mode = True
        _fsync(file)
        # renamed while open (the handle keeps the inode), so no reader can slip in between
        os.replace(partial, archive)
        fd = os.open(path, os.O_RDONLY)
        os.fsync(fd)
        os.close(fd)
        return cls(path, file, lock)

    @staticmethod
    def _open_file(path: Path, mode: str, *, attributes: bool = True, libver="latest") -> h5py.File:
        if not path.exists():
            raise StoreError(f"{path}: no such store (the directory does not exist)")
        if not path.is_dir():
            raise StoreError(f"{path}: not a store (not a directory)")
        archive = path / ARCHIVE_FILE
        if not archive.exists():
            raise StoreError(f"{path}: not a store (no {ARCHIVE_FILE} in it)")
        if not archive.is_file():
            # a directory or a FIFO (whose open had blocked for ever), not an HDF5 file
            raise StoreError(f"{archive}: not a store's archive (not a regular file)")
        try:
            file = _open_retrying(archive, mode, libver=libver)
        except OSError as exc:
            if mode != "r" or "already open for write" not in str(exc):
                raise StoreError(
                    f"{archive}: cannot be opened as HDF5 (truncated or corrupted?): {exc}"
                ) from None
            # a run is writing it, or one was killed: read it as a SWMR reader. Those retry
            # unreadable metadata for a long time, so a truncated file is caught first.
            _check_not_truncated(archive)
            try:
                file = h5py.File(archive, "r", libver="latest", swmr=True)
            except OSError as exc:
                raise StoreError(
                    f"{archive}: cannot be opened as HDF5 (truncated or corrupted?): {exc}"
                ) from None
        try:
            version = file.attrs.get("format_version")
            known = isinstance(version, (int, np.integer)) and int(version) in LIBVER_BOUNDS
            if not known:
                written = file.attrs.get("version", "an unknown version")
                readable = " and ".join(str(v) for v in LIBVER_BOUNDS)
                raise StoreError(
                    f"{archive}: store format version {version}, written by taxons {written}; "
                    f"this taxons ({__version__}) reads formats {readable}"
                )
            for group, names in (
                ("archive", ARCHIVE_FIELDS),
                ("history", tuple(HISTORY_FIELDS)),
                ("buffer", ("frames",)),
            ):
                for name in names:
                    if f"{group}/{name}" not in file:
                        raise StoreError(
                            f"{archive}: not a complete store: missing dataset /{group}/{name}"
                        )
                    _open_dataset(file, f"{group}/{name}")
            for name in ("job", "seed", "environment", "method", "param_count", "bounds"):
                if name not in file.attrs:
                    raise StoreError(f"{archive}: not a complete store: missing attribute {name}")
            if attributes:
                damage = damaged_attributes(file)
                if damage:
                    raise StoreError(damage[0])
        except BaseException:
            file.close()
            raise
        return file

    @classmethod
    def open(cls, path: str | Path, *, check_attributes: bool = True) -> Store:
        """Opens an existing store for reading (also while a run writes it).

        ``check_attributes=False`` opens one whose root attributes do not match their
        SHA-256 (for :func:`taxons.tools.verify.verify_store`, which lists the damage).

        Raises:
            StoreError: the directory or its ``archive.h5`` is missing, unreadable, of
                another format version, lacks a dataset, or an attribute it is run and read
                by (the job text, the environment, ...) changed on disk.
        """
        path = Path(path)
        return cls(path, cls._open_file(path, "r", attributes=check_attributes))

    @classmethod
    def reopen(
        cls,
        path: str | Path,
        *,
        generation: int,
        archive_size: int,
        latents: np.ndarray,
        job_toml: str,
        provenance: dict | None = None,
    ) -> Store:
        """Opens a store to continue its run from a checkpoint.

        Everything past the checkpoint (a generation that was being written, rows archived
        after it) is cut off, the archived latent codes are set to the checkpoint's, the
        job text is replaced (a resumed run may have a larger budget), and ``provenance``, this
        session's record, is added to :attr:`provenance`. Nothing is changed unless the store,
        its lock and the checkpoint all check out.

        Raises:
            StoreError: the store is unusable, read-only, in use, or holds less than its
                checkpoint says.
        """
        path = Path(path)
        reader = cls._open_file(path, "r")  # every check before anything is written
        try:
            # HDF5 outside SWMR mode writes metadata in no safe order: a flush that fails half
            # way (a full disk) had left a file no library opens, so the space the writes
            # below may take is reserved first (see taxons.io.space), and the session must
            # get as far as its first generation and checkpoint
            need = METADATA_BOUND + latents.nbytes + len(job_toml.encode())
            need += len(json.dumps(provenance or {}).encode())
            need += len(str(reader.attrs.get("provenance", "")))
            first = _write_bound(_store_datasets(reader).values())
            libver = LIBVER_BOUNDS[int(reader.attrs["format_version"])]
        finally:
            reader.close()

        def room() -> None:
            # with the lock held, before the first byte is written: a refusal here leaves
            # the store as it was (temporaries of interrupted writes aside, which it frees)
            remove_temporaries(path / CHECKPOINT_DIR)
            total = need + first + checkpoint_bytes(path / CHECKPOINT_DIR)
            require_free(path, total, "resuming (a generation and its checkpoint)")

        lock = cls._take_over(path, before=room)
        try:
            file = cls._open_file(path, "r+", libver=libver)
            try:
                reserve(
                    file.id.get_vfd_handle(),
                    int(file.id.get_filesize()),
                    need,
                    path=path / ARCHIVE_FILE,
                    what="resuming",
                )
                cls._truncate(file, generation, archive_size, latents)
                file.attrs["job"] = job_toml
                if provenance:
                    sessions = _provenance(file) + [provenance]
                    file.attrs["provenance"] = json.dumps(sessions)
                seal_attributes(file)
                file.flush()
                _fsync(file)
                file.swmr_mode = True
            except BaseException:
                file.close()
                raise
        except BaseException:
            lock.release()
            raise
        return cls(path, file, lock)

    @classmethod
    def settle(cls, path: str | Path) -> None:
        """Clears the flag a killed writer left on a store that needs no more writing (a run
        killed after its last checkpoint), so that plain readers can open it.

        Raises:
            StoreError: the store is in use or read-only.
        """
        cls._take_over(Path(path)).release()

    @classmethod
    def upgrade(cls, path: str | Path) -> int:
        """Rewrites a store of an older format in today's (:data:`FORMAT_VERSION`), dataset by
        dataset: the same values, shapes, chunks, checksums and attributes, within today's
        HDF5 bounds (an HDF5 copy would keep the old layout messages). Returns the format the
        store had; one already in today's format is left untouched.

        The new file is built beside ``archive.h5`` and renamed over it, so a failure or a
        kill part way leaves the store as it was; every chunk is read, so a damaged one
        stops the upgrade (with its checksum error) before anything is replaced.

        Raises:
            StoreError: not a store, another format than those readable, in use, read-only,
                damaged, or too little free space for the copy.
        """
        path = Path(path)
        with cls._open_file(path, "r") as reader:  # format, datasets and attributes checked
            version = int(reader.attrs["format_version"])
        if version == FORMAT_VERSION:
            return version
        archive = path / ARCHIVE_FILE
        partial = path / (ARCHIVE_FILE + ".partial")

        def room() -> None:
            need = archive.stat().st_size + METADATA_BOUND
            require_free(path, need, "upgrading the store's format (a copy of archive.h5)")

        try:
            lock = cls._take_over(path, before=room)
        except DiskFullError as exc:
            raise StoreError(str(exc)) from None
        try:
            with (
                h5py.File(archive, "r") as old,
                h5py.File(partial, "w", libver=LIBVER_BOUNDS[FORMAT_VERSION]) as new,
            ):
                for key, value in old.attrs.items():
                    new.attrs[key] = value
                new.attrs["format_version"] = FORMAT_VERSION
                for name in cls.DATASETS:
                    _copy_dataset(old[name], new, name)
                seal_attributes(new)
                new.flush()
                new.swmr_mode = True  # as a new store leaves it
                _fsync(new)
            os.replace(partial, archive)
            fd = os.open(path, os.O_RDONLY)
            os.fsync(fd)
            os.close(fd)
        except (OSError, RuntimeError) as exc:
            partial.unlink(missing_ok=True)
            raise StoreError(f"{archive}: not upgraded, the store is as it was: {exc}") from None
        except BaseException:
            partial.unlink(missing_ok=True)
            raise
        finally:
            lock.release()
        return version

    @staticmethod
    def _take_over(path: Path, *, before=None) -> StoreLock:
        """Locks a store for writing and clears the "open for writing" flag that a killed
        writer leaves in HDF5's superblock (with the lock held, no writer is alive).
        ``before()`` runs with the lock held, before the flag is touched.

        Raises:
            StoreError: the store is read-only or in use.
        """
        if not writable(path) or not writable(path / ARCHIVE_FILE):
            raise StoreError(f"{path}: the store is read-only; resuming needs to write to it")
        lock = StoreLock(path)
        lock.acquire()
        try:
            if before is not None:
                before()
            clear_status_flags(path / ARCHIVE_FILE)
        except BaseException:
            lock.release()
            raise
        return lock

    @staticmethod
    def _truncate(file: h5py.File, generation: int, archive_size: int, latents: np.ndarray) -> None:
        have_g = file["history/generation"].shape[0]
        have_n = file["archive/params"].shape[0]
        if have_g < generation or have_n < archive_size:
            raise StoreError(
                f"{file.filename}: holds {have_g} generations and {have_n} archived policies, "
                f"fewer than its checkpoint ({generation}, {archive_size}): the store was damaged"
            )
        for name in ARCHIVE_FIELDS:
            file[f"archive/{name}"].resize(archive_size, axis=0)
        for name in HISTORY_FIELDS:
            file[f"history/{name}"].resize(generation, axis=0)
        file["archive/latents"][:archive_size] = latents

    @property
    def archive_size(self) -> int:
        return int(self.file["archive/params"].shape[0])

    @property
    def generations_done(self) -> int:
        """Complete generations. A reader keeps seeing the count of its first look, so that
        its reads agree with each other while a run writes; :meth:`refresh` moves it on."""
        if self.file.mode != "r":
            return int(self.file["history/generation"].shape[0])
        if self._view is None:
            self._view = int(self._dataset("history/generation").shape[0])
        return self._view

    def refresh(self) -> None:
        """Lets a reader's next read see the generations written since its last look."""
        self._view = None

    def _dataset(self, name: str) -> h5py.Dataset:
        """The dataset ``name``, refreshed when read while a writer appends (SWMR): a reader's
        view of a dataset's length is otherwise the one it first saw."""
        ds = _open_dataset(self.file, name)
        if self.file.swmr_mode and self.file.mode == "r":
            ds.refresh()
        return ds

    def _read(self, name: str, selection=slice(None)) -> np.ndarray:
        """``selection`` of dataset ``name``; a damaged chunk (a checksum mismatch, a bad
        compression block) raises :class:`StoreError` naming the dataset, not h5py's error."""
        ds = self._dataset(name)
        try:
            return self._read_chunks(ds, selection)
        except (OSError, RuntimeError, ValueError) as exc:
            raise StoreError(f"{self.file.filename}: /{name} is damaged: {_damage(exc)}") from None

    def _read_chunks(self, ds: h5py.Dataset, selection):
        """``ds[selection]``, read again for a while when a live writer may be rewriting a
        chunk under a SWMR reader: the writer rewrites the chunk that new rows go into (old
        rows with the same bytes), and a read that meets it half written fails its checksum,
        though nothing on disk is damaged. A damaged chunk fails every try."""
        live = self.file.swmr_mode and self.file.mode == "r"
        deadline = time.monotonic() + (2.0 if live else 0.0)
        while True:
            try:
                return ds[selection]
            except (OSError, RuntimeError, ValueError):
                if time.monotonic() >= deadline:
                    raise
                time.sleep(0.02)
                ds.refresh()

    DATASETS = (
        *(f"archive/{n}" for n in ARCHIVE_FIELDS),
        *(f"history/{n}" for n in HISTORY_FIELDS),
        "buffer/frames",
    )

    def damaged(self) -> list[str]:
        """Reads every chunk of every dataset and returns one line per damaged one (an
        unreadable object header, a Fletcher-32 checksum mismatch); empty when all read.
        A store written without chunk checksums can only fail on its metadata, whose
        checksums HDF5 always keeps."""
        problems = []
        for name in self.DATASETS:
            try:
                ds = self._dataset(name)
            except StoreError as exc:
                problems.append(str(exc))
                continue
            if ds.shape[0] == 0:
                continue
            for chunk in ds.iter_chunks():
                try:
                    self._read_chunks(ds, chunk)
                except (OSError, RuntimeError, ValueError) as exc:
                    rows = chunk[0]
                    which = (
                        f"row {rows.start} is"
                        if rows.stop - rows.start == 1
                        else f"rows {rows.start}-{rows.stop - 1} are"
                    )
                    problems.append(
                        f"{self.file.filename}: /{name} {which} damaged: {_damage(exc)}"
                    )
        return problems

    def unchecked(self) -> list[str]:
        """The datasets written without Fletcher-32 checksums, whose data damage can pass
        unseen."""
        return [n for n in self.DATASETS if not self._dataset(n).fletcher32]

    def history(self) -> dict[str, np.ndarray]:
        """Every history column, for the complete generations."""
        # the count first: every other column was on disk before it grew
        g = self.generations_done
        return {name: self._read(f"history/{name}", slice(g)) for name in HISTORY_FIELDS}

    def archive(self) -> dict[str, np.ndarray]:
        """Every archive column of the complete generations, read whole."""
        g = self.generations_done
        n = int(self._read("history/archive_size", g - 1)) if g else 0
        return {name: self._read(f"archive/{name}", slice(n)) for name in ARCHIVE_FIELDS}

    def buffer(self, generations: range) -> np.ndarray:
        """The training-buffer frames of ``generations``, concatenated."""
        slots = self._dataset("buffer/frames").shape[0]
        parts = [self._read("buffer/frames", g % slots) for g in generations]
        return np.concatenate(parts) if parts else np.zeros((0, *FRAME_SHAPE), np.uint8)

    def append(self, record: GenerationRecord) -> None:
        """Writes one generation and makes it durable.

        A failed write (a full disk, an I/O error) raises ``OSError`` with the cause's errno,
        whichever layer met it (h5py raises ``RuntimeError`` from a flush), and marks the
        store :attr:`broken`: HDF5's cache then holds writes it cannot make, and flushing or
        closing the file again would fail again (or crash the process at exit), so
        :meth:`close` only releases the lock. What the last successful flush wrote stays on
        disk, and ``taxons resume`` continues from the checkpoint.

        Order: relabelled latents, new archive rows and the buffer slot, the history row;
        flush and fsync. The run (:mod:`taxons.run.session`) writes the checkpoint only after this
        returns, so a kill at any point leaves the store readable and the checkpoint at this
        generation or the one before, whose rows are all here. The history row's
        ``time_store`` is filled in afterwards, in place, as is ``time_checkpoint`` by
        :meth:`note_checkpoint`; both reach the disk with the next generation's flush.
        """
        try:
            self._append(record)
        except DiskFullError:
            raise  # refused before anything was written: the store is whole and open
        except RuntimeError as exc:
            self.broken = True
            raise _os_error(exc) from None
        except OSError:
            self.broken = True
            raise

    def write_bound(self) -> int:
        """Bytes one generation may add to ``archive.h5``, at most: every dataset's chunks
        that its rows can touch written anew (a chunk with a checksum is rewritten whole, and
        may move), all the latent codes (rewritten after a training), and room for HDF5's
        metadata. What :meth:`append` reserves before it writes."""
        ds_ = self._datasets()
        if self._bound is None:  # the chunks' part, fixed for the store's life
            self._bound = _write_bound(ds_.values()) - self._latents_bytes()
        return self._bound + self._latents_bytes()

    def _latents_bytes(self) -> int:
        # the archive's rows times the codes' width: read from the store's own count, not
        # from h5py's shape (a few hundred microseconds a look)
        latents = self._datasets()["archive/latents"]
        if self._latent_row is None:
            self._latent_row = int(np.prod(latents.shape[1:])) * latents.dtype.itemsize
        return int(latents.shape[0]) * self._latent_row

    def _reserve(self, length: int, what: str) -> None:
        """Reserves ``length`` bytes past what HDF5 has allocated (see :mod:`taxons.io.space`),
        so that the writes that follow cannot meet a full disk half way."""
        reserve(
            self.file.id.get_vfd_handle(),
            int(self.file.id.get_filesize()),
            length,
            path=self.path / ARCHIVE_FILE,
            what=what,
        )

    def _append(self, record: GenerationRecord) -> None:
        start = time.perf_counter()
        g = int(record.history.generation)
        # before any write: a disk too full for the generation fails here, with the file whole
        self._reserve(self.write_bound(), f"generation {g}'s write")
        ds_ = self._datasets()
        n, q = self.archive_size, len(record.params)
        if record.relabelled is not None:
            if record.relabelled.shape != (n, ds_["archive/latents"].shape[1]):
                raise ValueError(
                    f"relabelled latents {record.relabelled.shape} do not match the archive's "
                    f"{n} rows"
                )
            ds_["archive/latents"][:n] = record.relabelled
            fault_point("store-latents", g)
        rows = {
            "params": record.params,
            "frames": record.frames,
            "latents": record.latents,
            "positions": record.positions,
            "generation": np.full(q, g, dtype=np.int32),
            "score": record.score,
            "metric": np.full(q, record.metric, dtype=np.int8),
        }
        for name, values in rows.items():
            ds = ds_[f"archive/{name}"]
            ds.resize(n + q, axis=0)
            ds[n:] = values
        if record.buffer_frames is not None:
            ds = ds_["buffer/frames"]
            ds[g % ds.shape[0]] = record.buffer_frames
        fault_point("store-rows", g)
        row = self.generations_done
        history = record.history
        for name in HISTORY_FIELDS:
            if name != "generation":
                ds = ds_[f"history/{name}"]
                ds.resize(row + 1, axis=0)
                ds[row] = getattr(history, name)
        # "generation" last, in a flush of its own: SWMR orders what readers see only between
        # flushes, and this column's length is the number of complete generations they see
        self.file.flush()
        ds = ds_["history/generation"]
        ds.resize(row + 1, axis=0)
        ds[row] = history.generation
        self.file.flush()
        _fsync(self.file)
        ds_["history/time_store"][row] = time.perf_counter() - start

    def note_checkpoint(self, seconds: float) -> None:
        """Records the time the checkpoint after the last generation took, in its history
        row (in place: it reaches the disk with the next flush)."""
        try:
            self._datasets()["history/time_checkpoint"][self.generations_done - 1] = seconds
        except RuntimeError as exc:
            self.broken = True
            raise _os_error(exc) from None

    @property
    def job_text(self) -> str:
        """The run's job file as TOML, as the store keeps it (a resume that extends the budget
        rewrites it)."""
        return str(self.file.attrs["job"])

    @property
    def job(self) -> Job:
        """The run's job, parsed from :attr:`job_text`.

        Raises:
            JobError: the stored job does not parse (a store damaged or from a newer taxons).
        """
        return parse_job(self.job_text)

    @property
    def run_id(self) -> str:
        """The run's id, one for every session of the run (its recordings share it).

        A store made before run ids gets one derived from what never changes in it.
        """
        attrs = self.file.attrs
        if "run_id" in attrs:
            return str(attrs["run_id"])
        identity = f"taxons:{attrs['seed']}:{attrs['method']}:{self.path.resolve()}"
        return str(uuid.uuid5(uuid.NAMESPACE_URL, identity))

    @property
    def provenance(self) -> list[dict]:
        """One record per session of the run (its start, then each resume), in order: what it
        ran on (:func:`taxons.util.provenance.session_provenance`). Empty for a store made before
        taxons recorded it."""
        return _provenance(self.file)

    @property
    def bounds(self) -> np.ndarray:
        """The ground-truth bounds, float64 ((x_min, x_max), (y_min, y_max)); NaN without."""
        return np.asarray(self.file.attrs["bounds"], dtype=np.float64)

    @property
    def param_count(self) -> int:
        """The length of a policy's parameter vector."""
        return int(self.file.attrs["param_count"])

    @property
    def identity(self) -> dict[str, str | int]:
        """What the run is: environment, method and seed, and the taxons version that made it."""
        attrs = self.file.attrs
        return {
            "environment": str(attrs["environment"]),
            "method": str(attrs["method"]),
            "seed": int(attrs["seed"]),
            "version": str(attrs["version"]),
        }

    def summary(self) -> dict[str, float | int]:
        """The run's state: generation, evaluations, archive size and coverage."""
        g = self.generations_done

        def last(name: str) -> np.generic:
            return self._read(f"history/{name}", g - 1)

        return {
            "generation": g,
            "evaluations": int(last("evaluations")) if g else 0,
            # from the history row, so a reader racing the writer sees one generation's figures
            "archive_size": int(last("archive_size")) if g else 0,
            "coverage": float(last("coverage")) if g else 0.0,
        }

    def close(self) -> None:
        if self.broken:
            # the file is left as the last successful flush made it (see append)
            if self.lock is not None:
                self.lock.release()
            return
        if self.file.id.valid:
            writing = self.file.mode != "r"
            self.file.flush()
            self.file.close()
            if writing:
                _trim_reservation(self.path / ARCHIVE_FILE)
        if self.lock is not None:
            self.lock.release()

    def __enter__(self) -> Store:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


#: the root attributes a run is resumed and read by, each under a SHA-256 kept in
#: ``attributes_sha256`` (a JSON object, name to hex digest)
SEALED_ATTRIBUTES = (
    "job",
    "version",
    "format_version",
    "seed",
    "environment",
    "method",
    "param_count",
    "bounds",
    "metric_names",
    "run_id",
    "provenance",
)
ATTRIBUTES_DIGEST = "attributes_sha256"


def _attribute_sha256(value) -> str:
    """SHA-256 of an attribute's value as h5py reads it: text by its characters, numbers by
    their dtype, shape and bytes."""
    array = np.asarray(value)
    if array.dtype.kind in "OUS":
        items = [v.decode() if isinstance(v, bytes) else str(v) for v in array.ravel()]
        data = json.dumps([list(array.shape), items]).encode()
    else:
        data = f"{array.dtype.str}:{array.shape}:".encode() + array.tobytes()
    return hashlib.sha256(data).hexdigest()


def seal_attributes(file: h5py.File) -> None:
    """Records the SHA-256 of every sealed attribute the file has (after writing them)."""
    digests = {
        name: _attribute_sha256(file.attrs[name])
        for name in SEALED_ATTRIBUTES
        if name in file.attrs
    }
    file.attrs[ATTRIBUTES_DIGEST] = json.dumps(digests, sort_keys=True)


def damaged_attributes(file: h5py.File) -> list[str]:
    """One line per sealed attribute that no longer matches its recorded SHA-256, or whose
    record is missing; empty for a whole file and for one written before the seals (taxons
    0.2.0 before issue 59), which has no record to check."""
    # read once: each of h5py's attribute reads costs a few hundred microseconds
    attrs = dict(file.attrs.items())
    recorded = attrs.get(ATTRIBUTES_DIGEST)
    if recorded is None:
        return []
    where = file.filename
    try:
        digests = json.loads(str(recorded))
        if not isinstance(digests, dict) or not all(
            isinstance(k, str) and isinstance(v, str) for k, v in digests.items()
        ):
            raise ValueError("not an object of names and digests")
    except ValueError as exc:
        return [f"{where}: the attribute {ATTRIBUTES_DIGEST} is damaged ({exc})"]
    problems = [
        f"{where}: the attribute {name} has no recorded SHA-256"
        for name in SEALED_ATTRIBUTES
        if name in attrs and name not in digests
    ]
    for name, digest in digests.items():
        if name not in attrs:
            problems.append(f"{where}: the attribute {name} is missing")
        elif _attribute_sha256(attrs[name]) != digest:
            problems.append(
                f"{where}: the attribute {name} is damaged: it does not match its recorded "
                "SHA-256 (it changed on disk)"
            )
    return problems


#: the directories that commands reading a run write into its store (replay, reach)
_STORE_OUTPUTS = ("replays", "reach")


def _not_of_a_store(path: Path) -> str | None:
    """The first entry of directory ``path`` that a taxons store does not hold (a user's
    file, which a new run must not delete), or None."""
    for entry in sorted(path.iterdir()):
        name = entry.name
        if entry.is_dir() and name == CHECKPOINT_DIR:
            for inner in sorted(entry.iterdir()):
                if not re.fullmatch(r"(state\.npz|autoencoder-\d+\.pt)(\.tmp)?", inner.name):
                    return f"{CHECKPOINT_DIR}/{inner.name}"
        elif entry.is_dir() and name in _STORE_OUTPUTS:
            continue
        elif not (
            entry.is_file()
            and (
                name in (ARCHIVE_FILE, ARCHIVE_FILE + ".partial", LOCK_FILE)
                or re.fullmatch(r"run(-\d+)?\.rrd", name)
            )
        ):
            return name
    return None


def _store_datasets(file: h5py.File) -> dict[str, h5py.Dataset]:
    """Every dataset a generation writes, by name."""
    names = [f"archive/{n}" for n in file["archive"]]
    names += [f"history/{n}" for n in HISTORY_FIELDS] + ["buffer/frames"]
    return {n: file[n] for n in names if n in file}


def _write_bound(datasets) -> int:
    """:meth:`Store.write_bound` of these datasets (every one of a store's)."""
    total, latents = METADATA_BOUND, 0
    for ds in datasets:
        total += 2 * int(np.prod(ds.chunks)) * ds.dtype.itemsize if ds.chunks else 0
        if ds.name == "/archive/latents":
            latents = int(np.prod(ds.shape)) * ds.dtype.itemsize
    return total + latents


def _os_error(exc: RuntimeError) -> OSError:
    """h5py's ``RuntimeError`` from a failed write as the ``OSError`` it stands for: HDF5's
    message carries the system's errno ("errno = 28, error message = 'No space left...'")."""
    text = str(exc)
    found = re.search(r"errno = (\d+)", text)
    code = int(found.group(1)) if found else errno.EIO
    return OSError(code, os.strerror(code))


def _open_dataset(file: h5py.File, name: str) -> h5py.Dataset:
    """Dataset ``name`` of ``file``; a damaged object header (HDF5 checks its metadata's
    checksums) raises :class:`StoreError` naming it, where h5py raises a bare ``KeyError``."""
    try:
        return file[name]
    except (KeyError, OSError, RuntimeError) as exc:
        text = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
        raise StoreError(f"{file.filename}: /{name} is damaged: {text}") from None


def _damage(exc: Exception) -> str:
    """HDF5's message for a chunk that failed to read, with what it means here."""
    text = str(exc)
    if "filter returned failure" in text:
        return f"its checksum does not match, the data changed on disk ({text})"
    return text


def _open_retrying(archive: Path, mode: str, seconds: float = 5.0, *, libver="latest") -> h5py.File:
    """Opens ``archive``, waiting while HDF5's own file lock is held: a writer switching to
    SWMR mode, or a reader that opened it just then, holds it for a moment only.

    Locking: one writer at a time is the store's own lock's job (:class:`StoreLock`, taken
    before any write). HDF5's file lock (flock) is used by readers only: a reader holds a
    shared one for as long as it has the file open, so a writer that asked for HDF5's
    exclusive lock could not resume beside a live reader, which the store promises. Writers
    open without it (``locking=False``).
    """
    deadline = time.monotonic() + seconds
    locking = {} if mode == "r" else {"locking": False}
    while True:
        try:
            return h5py.File(archive, mode, libver=libver, **locking)
        except OSError as exc:
            if "unable to lock file" not in str(exc) or time.monotonic() > deadline:
                raise
            time.sleep(0.05)


def _copy_dataset(source: h5py.Dataset, file: h5py.File, name: str) -> None:
    """Makes ``name`` in ``file`` as ``source`` was made (see :meth:`Store._create_file`) and
    copies its values a chunk's rows at a time."""
    copy = file.create_dataset(
        name,
        shape=source.shape,
        maxshape=source.maxshape,
        dtype=source.dtype,
        chunks=source.chunks,
        fletcher32=source.fletcher32,
    )
    for key, value in source.attrs.items():
        copy.attrs[key] = value
    step = source.chunks[0] if source.chunks else max(1, len(source))
    for start in range(0, len(source), step):
        copy[start : start + step] = source[start : start + step]


def _stored_eof(archive: Path) -> int | None:
    """The end of file a (version 2 or 3) superblock records, or None for another."""
    with open(archive, "rb") as f:
        head = f.read(48)
    if head[:8] != b"\x89HDF\r\n\x1a\n" or head[8] not in (2, 3) or head[9] != 8:
        return None
    return int.from_bytes(head[28:36], "little")


def _trim_reservation(archive: Path) -> None:
    """Cuts a closed ``archive.h5`` back to the end HDF5 recorded, dropping what the last
    write reserved and did not use (see :mod:`taxons.io.space`), so a store at rest holds its
    data only."""
    end = _stored_eof(archive)
    if end is not None and archive.stat().st_size > end:
        os.truncate(archive, end)


def _check_not_truncated(archive: Path) -> None:
    """Compares the file's size with the end of file its superblock (version 2 or 3) records."""
    with open(archive, "rb") as f:
        head = f.read(48)
    if head[:8] != b"\x89HDF\r\n\x1a\n" or head[8] not in (2, 3) or head[9] != 8:
        return
    stored_eof = int.from_bytes(head[28:36], "little")
    size = archive.stat().st_size
    if size < stored_eof:
        raise StoreError(
            f"{archive}: cannot be opened as HDF5 (truncated or corrupted?): the file has "
            f"{size} bytes, its superblock says {stored_eof}"
        )


def _loaded_libhdf5() -> ctypes.CDLL:
    """The HDF5 library h5py itself uses (its property list ids are only valid there)."""
    with open("/proc/self/maps") as maps:
        paths = {line.split()[-1] for line in maps if "libhdf5" in line and "_hl" not in line}
    paths = [p for p in paths if os.path.basename(p).startswith("libhdf5")]
    if len(paths) != 1:
        raise StoreError(
            "cannot find the HDF5 library h5py uses (to clear a crashed "
            "writer's flag, run 'h5clear -s STORE/archive.h5' by hand)"
        )
    return ctypes.CDLL(paths[0])


def clear_status_flags(archive: Path) -> None:
    """Clears the superblock's "open for writing" flags that a killed writer leaves behind,
    as ``h5clear -s`` does: through the file-access property "clear_status_flags"."""
    lib = _loaded_libhdf5()
    lib.H5Pset.argtypes = [ctypes.c_int64, ctypes.c_char_p, ctypes.c_void_p]
    fapl = h5py.h5p.create(h5py.h5p.FILE_ACCESS)
    # the lowest bound any store uses, so that rewriting the superblock upgrades nothing
    fapl.set_libver_bounds(h5py.h5f.LIBVER_V110, h5py.h5f.LIBVER_LATEST)
    # the writer's side: the store's own lock is held, and a reader's shared HDF5 lock must
    # not stop it (see _open_retrying)
    fapl.set_file_locking(False, True)
    flag = ctypes.c_bool(True)
    if lib.H5Pset(fapl.id, b"clear_status_flags", ctypes.byref(flag)) < 0:
        raise StoreError(f"{archive}: cannot clear HDF5's status flags")
    try:
        h5py.h5f.open(os.fsencode(archive), h5py.h5f.ACC_RDWR, fapl=fapl).close()
    except OSError as exc:
        raise StoreError(
            f"{archive}: cannot be opened as HDF5 (truncated or corrupted?): {exc}"
        ) from None


def _provenance(file: h5py.File) -> list[dict]:
    text = file.attrs.get("provenance")
    if text is None:
        return []
    try:
        sessions = json.loads(str(text))
    except ValueError:
        return []
    return [s for s in sessions if isinstance(s, dict)] if isinstance(sessions, list) else []


def _fsync(file: h5py.File) -> None:
    """Makes what HDF5 has flushed durable (it only hands it to the kernel)."""
    os.fsync(file.id.get_vfd_handle())
