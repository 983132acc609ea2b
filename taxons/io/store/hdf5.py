"""What the store needs of HDF5 below h5py's interface: its errors in the store's words, its
file lock, the superblock's end of file and status flags, attribute seals, and fsync."""

from __future__ import annotations

import ctypes
import errno
import hashlib
import json
import os
import re
import time
from pathlib import Path

import h5py
import numpy as np

from taxons.core.records import HISTORY_FIELDS
from taxons.io.store.schema import ATTRIBUTES_DIGEST, METADATA_BOUND, SEALED_ATTRIBUTES, StoreError


def attribute_sha256(value) -> str:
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
        name: attribute_sha256(file.attrs[name]) for name in SEALED_ATTRIBUTES if name in file.attrs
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
        elif attribute_sha256(attrs[name]) != digest:
            problems.append(
                f"{where}: the attribute {name} is damaged: it does not match its recorded "
                "SHA-256 (it changed on disk)"
            )
    return problems


def store_datasets(file: h5py.File) -> dict[str, h5py.Dataset]:
    """Every dataset a generation writes, by name."""
    names = [f"archive/{n}" for n in file["archive"]]
    names += [f"history/{n}" for n in HISTORY_FIELDS] + ["buffer/frames"]
    return {n: file[n] for n in names if n in file}


def datasets_write_bound(datasets) -> int:
    """:meth:`Store.write_bound` of these datasets (every one of a store's)."""
    total, latents = METADATA_BOUND, 0
    for ds in datasets:
        total += 2 * int(np.prod(ds.chunks)) * ds.dtype.itemsize if ds.chunks else 0
        if ds.name == "/archive/latents":
            latents = int(np.prod(ds.shape)) * ds.dtype.itemsize
    return total + latents


def os_error(exc: RuntimeError) -> OSError:
    """h5py's ``RuntimeError`` from a failed write as the ``OSError`` it stands for: HDF5's
    message carries the system's errno ("errno = 28, error message = 'No space left...'")."""
    text = str(exc)
    found = re.search(r"errno = (\d+)", text)
    code = int(found.group(1)) if found else errno.EIO
    return OSError(code, os.strerror(code))


def open_dataset(file: h5py.File, name: str) -> h5py.Dataset:
    """Dataset ``name`` of ``file``; a damaged object header (HDF5 checks its metadata's
    checksums) raises :class:`StoreError` naming it, where h5py raises a bare ``KeyError``."""
    try:
        return file[name]
    except (KeyError, OSError, RuntimeError) as exc:
        text = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
        raise StoreError(f"{file.filename}: /{name} is damaged: {text}") from None


def damage(exc: Exception) -> str:
    """HDF5's message for a chunk that failed to read, with what it means here."""
    text = str(exc)
    if "filter returned failure" in text:
        return f"its checksum does not match, the data changed on disk ({text})"
    return text


def open_retrying(archive: Path, mode: str, seconds: float = 5.0, *, libver="latest") -> h5py.File:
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


def copy_dataset(source: h5py.Dataset, file: h5py.File, name: str) -> None:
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


def stored_eof(archive: Path) -> int | None:
    """The end of file a (version 2 or 3) superblock records, or None for another."""
    with open(archive, "rb") as f:
        head = f.read(48)
    if head[:8] != b"\x89HDF\r\n\x1a\n" or head[8] not in (2, 3) or head[9] != 8:
        return None
    return int.from_bytes(head[28:36], "little")


def trim_reservation(archive: Path) -> None:
    """Cuts a closed ``archive.h5`` back to the end HDF5 recorded, dropping what the last
    write reserved and did not use (see :mod:`taxons.io.space`), so a store at rest holds its
    data only."""
    end = stored_eof(archive)
    if end is not None and archive.stat().st_size > end:
        os.truncate(archive, end)


def check_not_truncated(archive: Path) -> None:
    """Compares the file's size with the end of file its superblock (version 2 or 3) records."""
    stored = stored_eof(archive)
    size = archive.stat().st_size
    if stored is not None and size < stored:
        raise StoreError(
            f"{archive}: cannot be opened as HDF5 (truncated or corrupted?): the file has "
            f"{size} bytes, its superblock says {stored}"
        )


def loaded_libhdf5() -> ctypes.CDLL:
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
    lib = loaded_libhdf5()
    lib.H5Pset.argtypes = [ctypes.c_int64, ctypes.c_char_p, ctypes.c_void_p]
    fapl = h5py.h5p.create(h5py.h5p.FILE_ACCESS)
    # the lowest bound any store uses, so that rewriting the superblock upgrades nothing
    fapl.set_libver_bounds(h5py.h5f.LIBVER_V110, h5py.h5f.LIBVER_LATEST)
    # the writer's side: the store's own lock is held, and a reader's shared HDF5 lock must
    # not stop it (see open_retrying)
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


def stored_provenance(file: h5py.File) -> list[dict]:
    text = file.attrs.get("provenance")
    if text is None:
        return []
    try:
        sessions = json.loads(str(text))
    except ValueError:
        return []
    return [s for s in sessions if isinstance(s, dict)] if isinstance(sessions, list) else []


def fsync(file: h5py.File) -> None:
    """Makes what HDF5 has flushed durable (it only hands it to the kernel)."""
    os.fsync(file.id.get_vfd_handle())
