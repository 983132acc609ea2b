"""The run store: a directory holding ``archive.h5``, the repertoire and the run's history.

Its datasets (``/archive`` one row per archived policy, ``/history`` one row per generation,
``/buffer/frames`` the training buffer) are the columns :mod:`taxons.core.records` defines,
with their dtypes, shapes, descriptions and units (the table below, as ``docs/store.md`` gives
it); each dataset carries its description and units as attributes, and HDF5's Fletcher-32
checksums (one per chunk), so that a flipped bit fails the read that meets it
(:class:`StoreError`) instead of passing as a value; ``taxons verify`` reads every chunk. The
root attributes (the job as TOML, the seed, environment, method, ...) are sealed by their
SHA-256 (:data:`SEALED_ATTRIBUTES`).

Generations are written whole: archive rows and buffer slot first, the history row last
(its ``generation`` column last of all, so that its length counts complete generations and
``history/archive_size`` of the last one counts their archive rows), flushed and fsync'ed,
then the checkpoint (``taxons.io.checkpoint``). The file is in HDF5's SWMR mode while a run
writes it, so readers see a consistent file at every moment, and so does a resumed run after a
kill: it truncates everything past the checkpoint.

A run holds an exclusive ``fcntl`` lock on ``STORE/lock``; the kernel drops it when the process
dies, so a killed run never blocks ``taxons resume``.

The package: :mod:`.schema` (the format, the datasets, the sealed attributes), :mod:`.layout`
(the directory), :mod:`.lock`, :mod:`.hdf5` (HDF5 below h5py), :mod:`.reader`
(:class:`StoreReader`) and :mod:`.writer` (:class:`Store`, a reader that also writes).

"""

from taxons.core.records import HISTORY_FIELDS, GenerationRecord, schema_table
from taxons.io.store.hdf5 import damaged_attributes, seal_attributes
from taxons.io.store.layout import ARCHIVE_FILE, LOCK_FILE, is_store, stores_under
from taxons.io.store.lock import StoreLock
from taxons.io.store.reader import StoreReader
from taxons.io.store.schema import (
    ARCHIVE_FIELDS,
    ATTRIBUTES_DIGEST,
    DATASET_ATTRIBUTES,
    FORMAT_VERSION,
    LIBVER_BOUNDS,
    SEALED_ATTRIBUTES,
    StoreError,
    StoreSchema,
)
from taxons.io.store.writer import Store

__doc__ += schema_table()

__all__ = [
    "ARCHIVE_FIELDS",
    "ARCHIVE_FILE",
    "ATTRIBUTES_DIGEST",
    "DATASET_ATTRIBUTES",
    "FORMAT_VERSION",
    "HISTORY_FIELDS",
    "LIBVER_BOUNDS",
    "LOCK_FILE",
    "SEALED_ATTRIBUTES",
    "GenerationRecord",
    "Store",
    "StoreError",
    "StoreLock",
    "StoreReader",
    "StoreSchema",
    "damaged_attributes",
    "is_store",
    "seal_attributes",
    "stores_under",
]
