"""Writing a store: making one, resuming one from its checkpoint, appending a generation whole
and durable, and upgrading an older format."""

from __future__ import annotations

import json
import os
import re
import shutil
import time
import uuid
from pathlib import Path

import h5py
import numpy as np

from taxons import __version__
from taxons.core.methods import METRIC_NAMES
from taxons.core.records import HISTORY_FIELDS, GenerationRecord
from taxons.envs.environment import FRAME_SHAPE
from taxons.io.checkpoint import CHECKPOINT_DIR, checkpoint_bytes, remove_temporaries
from taxons.io.space import DiskFullError, require_free, reserve
from taxons.io.store.hdf5 import (
    clear_status_flags,
    copy_dataset,
    datasets_write_bound,
    fsync,
    os_error,
    seal_attributes,
    store_datasets,
    stored_provenance,
    trim_reservation,
)
from taxons.io.store.layout import ARCHIVE_FILE, STORE_OUTPUTS, not_of_a_store, writable
from taxons.io.store.lock import StoreLock
from taxons.io.store.reader import StoreReader
from taxons.io.store.schema import (
    ARCHIVE_FIELDS,
    FORMAT_VERSION,
    LIBVER_BOUNDS,
    METADATA_BOUND,
    StoreError,
    StoreSchema,
    make_datasets,
)
from taxons.util.faults import fault_point

__all__ = ["Store"]


class Store(StoreReader):
    """A run directory and its ``archive.h5``. Use :meth:`create`, :meth:`open` or
    :meth:`reopen`."""

    def __init__(self, path: Path, file: h5py.File, lock: StoreLock | None = None):
        super().__init__(path, file, lock)
        # the writer's datasets, looked up once: h5py's path lookups were a tenth of a
        # generation's store write
        self._writing: dict[str, h5py.Dataset] | None = None
        self._bound: int | None = None
        self._latent_row: int | None = None
        #: a write failed: the file must not be flushed or closed again (see append)
        self.broken = False

    def _datasets(self) -> dict[str, h5py.Dataset]:
        if self._writing is None:
            self._writing = store_datasets(self.file)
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
        stranger = not_of_a_store(path) if path.is_dir() else None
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
            if old.is_dir() and old.name in STORE_OUTPUTS:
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
        make_datasets(file, schema, checksums=checksums)
        seal_attributes(file)
        file.flush()
        # single-writer/multiple-reader mode: `taxons status` and user scripts may read the
        # store while the run writes it (no new datasets or attributes after this point)
        file.swmr_mode = True
        fsync(file)
        # renamed while open (the handle keeps the inode), so no reader can slip in between
        os.replace(partial, archive)
        fd = os.open(path, os.O_RDONLY)
        os.fsync(fd)
        os.close(fd)
        return cls(path, file, lock)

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
            first = datasets_write_bound(store_datasets(reader).values())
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
                    sessions = stored_provenance(file) + [provenance]
                    file.attrs["provenance"] = json.dumps(sessions)
                seal_attributes(file)
                file.flush()
                fsync(file)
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
                    copy_dataset(old[name], new, name)
                seal_attributes(new)
                new.flush()
                new.swmr_mode = True  # as a new store leaves it
                fsync(new)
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
            raise os_error(exc) from None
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
            self._bound = datasets_write_bound(ds_.values()) - self._latents_bytes()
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
        fsync(self.file)
        ds_["history/time_store"][row] = time.perf_counter() - start

    def note_checkpoint(self, seconds: float) -> None:
        """Records the time the checkpoint after the last generation took, in its history
        row (in place: it reaches the disk with the next flush)."""
        try:
            self._datasets()["history/time_checkpoint"][self.generations_done - 1] = seconds
        except RuntimeError as exc:
            self.broken = True
            raise os_error(exc) from None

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
                trim_reservation(self.path / ARCHIVE_FILE)
        if self.lock is not None:
            self.lock.release()

    def __enter__(self) -> Store:
        return self
