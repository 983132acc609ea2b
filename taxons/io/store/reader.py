"""Reading a store: the checks that make a directory a usable store, and the reads of its
archive, history, buffer and attributes, consistent while a run writes it (SWMR)."""

from __future__ import annotations

import time
import uuid
from pathlib import Path

import h5py
import numpy as np

from taxons import __version__
from taxons.core.job import Job, parse_job
from taxons.core.records import HISTORY_FIELDS
from taxons.envs.environment import FRAME_SHAPE
from taxons.io.store.hdf5 import (
    check_not_truncated,
    damage,
    damaged_attributes,
    open_dataset,
    open_retrying,
    stored_provenance,
)
from taxons.io.store.layout import ARCHIVE_FILE
from taxons.io.store.lock import StoreLock
from taxons.io.store.schema import ARCHIVE_FIELDS, DATASETS, LIBVER_BOUNDS, StoreError

__all__ = ["StoreReader"]


class StoreReader:
    """A run directory and its ``archive.h5``, open for reading (:meth:`open`); the writing
    side is :class:`taxons.io.store.Store`."""

    def __init__(self, path: Path, file: h5py.File, lock: StoreLock | None = None):
        self.path = path
        self.file = file
        self.lock = lock
        # a reader's view: the complete generations when it first looked (see refresh)
        self._view: int | None = None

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
            file = open_retrying(archive, mode, libver=libver)
        except OSError as exc:
            if mode != "r" or "already open for write" not in str(exc):
                raise StoreError(
                    f"{archive}: cannot be opened as HDF5 (truncated or corrupted?): {exc}"
                ) from None
            # a run is writing it, or one was killed: read it as a SWMR reader. Those retry
            # unreadable metadata for a long time, so a truncated file is caught first.
            check_not_truncated(archive)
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
                    open_dataset(file, f"{group}/{name}")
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
    def open(cls, path: str | Path, *, check_attributes: bool = True):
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

    def shape(self, name: str) -> tuple[int, ...]:
        """The on-disk shape of dataset ``name`` (``"archive/params"``, ...), rows past the
        complete generations included (a generation being written, or cut off by a kill)."""
        return tuple(int(d) for d in self._dataset(name).shape)

    def refresh(self) -> None:
        """Lets a reader's next read see the generations written since its last look."""
        self._view = None

    def _dataset(self, name: str) -> h5py.Dataset:
        """The dataset ``name``, refreshed when read while a writer appends (SWMR): a reader's
        view of a dataset's length is otherwise the one it first saw."""
        ds = open_dataset(self.file, name)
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
            raise StoreError(f"{self.file.filename}: /{name} is damaged: {damage(exc)}") from None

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

    #: every dataset of a store, by its path in the file
    DATASETS = DATASETS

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
                    problems.append(f"{self.file.filename}: /{name} {which} damaged: {damage(exc)}")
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
        return stored_provenance(self.file)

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
        if self.file.id.valid:
            self.file.close()
        if self.lock is not None:
            self.lock.release()

    def __enter__(self):
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
