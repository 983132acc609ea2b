"""What a store holds: its format, its datasets (made from the columns that
:mod:`taxons.core.records` defines once) and the root attributes a run is read by."""

from __future__ import annotations

from dataclasses import dataclass

import h5py
import numpy as np

from taxons.core.records import ARCHIVE_COLUMNS, BUFFER_COLUMN, HISTORY_COLUMNS, Column

__all__ = [
    "ARCHIVE_FIELDS",
    "ATTRIBUTES_DIGEST",
    "DATASETS",
    "DATASET_ATTRIBUTES",
    "FORMAT_VERSION",
    "LIBVER_BOUNDS",
    "METADATA_BOUND",
    "SEALED_ATTRIBUTES",
    "StoreError",
    "StoreSchema",
    "make_datasets",
]

#: the store's format: 2 holds the datasets of 1 within HDF5 1.10's file format, so that HDF5
#: 1.10 and later (its tools, and the languages built on it) read it; 1 was written with
#: h5py's ``libver="latest"``, whose formats under HDF5 2.0 no earlier library reads
FORMAT_VERSION = 2

#: the formats this taxons reads, resumes and verifies, each with the HDF5 format bounds its
#: writers use (SWMR needs 1.10's at least), so that a resumed store keeps its own
LIBVER_BOUNDS = {1: "latest", 2: ("v110", "v110")}

#: bytes a write may add to HDF5's metadata (object headers, chunk indices), at most
METADATA_BOUND = 1 << 20


ARCHIVE_FIELDS = tuple(ARCHIVE_COLUMNS)

#: every dataset of a store, by its path in the file, with its column
COLUMNS: dict[str, Column] = {
    **{f"archive/{name}": c for name, c in ARCHIVE_COLUMNS.items()},
    **{f"history/{name}": c for name, c in HISTORY_COLUMNS.items()},
    "buffer/frames": BUFFER_COLUMN,
}
DATASETS = tuple(COLUMNS)

#: what each dataset holds, written into its ``description`` and ``units`` attributes so a
#: store explains itself to h5py, HDFView or h5dump without docs/store.md
DATASET_ATTRIBUTES: dict[str, tuple[str, str]] = {
    name: (c.description, c.units) for name, c in COLUMNS.items()
}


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


def make_datasets(file: h5py.File, schema: StoreSchema, *, checksums: bool) -> None:
    """Makes every dataset of a new store in ``file``, empty but for the buffer's slots, with
    its description and units; the archive's widths and the buffer's size from ``schema``."""
    sizes = {"P": schema.param_count, "L": schema.descriptor_dim, "M": schema.population}
    for name, c in COLUMNS.items():
        shape = tuple(sizes.get(d, d) for d in c.shape)
        if name == "buffer/frames":
            file.create_dataset(
                name,
                shape=(schema.buffer_slots, *shape),
                dtype=c.dtype,
                chunks=(1, *shape),
                fletcher32=checksums,
            )
            continue
        rows = 64 if name == "archive/frames" else 1024
        file.create_dataset(
            name,
            shape=(0, *shape),
            maxshape=(None, *shape),
            dtype=c.dtype,
            chunks=(rows, *shape),
            fletcher32=checksums,
        )
    for name, (description, units) in DATASET_ATTRIBUTES.items():
        file[name].attrs["description"] = description
        file[name].attrs["units"] = units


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
