"""The run store: a directory holding ``archive.h5``, the repertoire and the run's history.

Schema of ``archive.h5`` (format version 1), N archived policies, G generations done:

``/archive`` (one row per archived policy, in the order they were archived)
    ``params`` float32 (N, P), ``frames`` uint8 (N, 64, 64, 3), ``latents`` float32 (N, L) (the
    current autoencoder's code of each frame: rewritten after every training),
    ``positions`` float32 (N, 2) (ground truth, never seen by the search), ``generation``
    int32 (N,), ``score`` float32 (N,) (the novelty or surprise the policy was selected with),
    ``metric`` int8 (N,) (0 novelty, 1 surprise).
``/history`` (one row per generation)
    ``generation`` int32, ``coverage`` float64 (percent), ``archive_size`` int64, ``metric``
    int8, ``evaluations`` int64 (so far), ``ae_loss`` float64 (last epoch's mean loss when the
    autoencoder trained that generation, else NaN), ``wall_time`` float64 (seconds since the
    run started), and the split of the generation's time: ``time_evaluate``,
    ``time_autoencoder``, ``time_novelty``, ``time_store`` float64 (seconds).
root attributes
    ``job`` (the job as TOML), ``version`` (the package's), ``format_version``, ``seed``,
    ``environment``, ``method``, ``param_count``, ``bounds``, ``metric_names``.

Generations are written whole: archive rows first, history row last, then the file is
flushed; ``generations_done`` always counts complete generations.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np

from taxons import __version__
from taxons.environment import FRAME_SHAPE, EnvironmentSpec
from taxons.job import Job

__all__ = [
    "ARCHIVE_FILE",
    "FORMAT_VERSION",
    "HISTORY_FIELDS",
    "METRIC_NAMES",
    "GenerationRecord",
    "Store",
    "StoreError",
]

ARCHIVE_FILE = "archive.h5"
FORMAT_VERSION = 1
METRIC_NAMES = ("novelty", "surprise")

HISTORY_FIELDS: dict[str, str] = {
    "generation": "int32",
    "coverage": "float64",
    "archive_size": "int64",
    "metric": "int8",
    "evaluations": "int64",
    "ae_loss": "float64",
    "wall_time": "float64",
    "time_evaluate": "float64",
    "time_autoencoder": "float64",
    "time_novelty": "float64",
    "time_store": "float64",
}


class StoreError(Exception):
    """A store that is missing, not a store, or cannot be used; the message says which."""


@dataclass(frozen=True)
class GenerationRecord:
    """One generation's additions to the store."""

    params: np.ndarray
    frames: np.ndarray
    latents: np.ndarray
    positions: np.ndarray
    score: np.ndarray
    metric: int
    history: dict[str, float]
    relabelled: np.ndarray | None = None
    """New latent codes of every row archived before this generation (after a training)."""


class Store:
    """A run directory and its ``archive.h5``. Use :meth:`create` or :meth:`open`."""

    def __init__(self, path: Path, file: h5py.File):
        self.path = path
        self.file = file

    @classmethod
    def create(
        cls, path: str | Path, *, job: Job, spec: EnvironmentSpec, force: bool = False
    ) -> Store:
        """Makes a new store at ``path``.

        Raises:
            StoreError: ``path`` already holds a store and ``force`` is false, or ``path``
                exists and is not a directory.
        """
        path = Path(path)
        archive = path / ARCHIVE_FILE
        if path.exists() and not path.is_dir():
            raise StoreError(f"{path}: exists and is not a directory")
        if archive.exists():
            if not force:
                raise StoreError(
                    f"{path}: a store is already there; use --force to replace it, "
                    f"or 'taxons status {path}' to see it"
                )
            archive.unlink()
        path.mkdir(parents=True, exist_ok=True)
        file = h5py.File(archive, "w", libver="latest")
        attrs = file.attrs
        attrs["job"] = job.to_toml()
        attrs["version"] = __version__
        attrs["format_version"] = FORMAT_VERSION
        attrs["seed"] = job.seed
        attrs["environment"] = job.environment.name
        attrs["method"] = job.method
        attrs["param_count"] = spec.param_count
        attrs["bounds"] = spec.bounds
        attrs["metric_names"] = list(METRIC_NAMES)
        P, L = spec.param_count, job.autoencoder.latent_dim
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
            )
        hist = file.create_group("history")
        for name, dtype in HISTORY_FIELDS.items():
            hist.create_dataset(name, shape=(0,), maxshape=(None,), dtype=dtype, chunks=(1024,))
        file.flush()
        # single-writer/multiple-reader mode: `taxons status` and user scripts may read the
        # store while the run writes it (no new datasets or attributes after this point)
        file.swmr_mode = True
        return cls(path, file)

    @classmethod
    def open(cls, path: str | Path, mode: str = "r") -> Store:
        """Opens an existing store; ``mode`` is "r" (read) or "r+" (read and write).

        Raises:
            StoreError: the directory or its ``archive.h5`` is missing, unreadable, or of
                another format version.
        """
        path = Path(path)
        if not path.exists():
            raise StoreError(f"{path}: no such store (the directory does not exist)")
        if not path.is_dir():
            raise StoreError(f"{path}: not a store (not a directory)")
        archive = path / ARCHIVE_FILE
        if not archive.exists():
            raise StoreError(f"{path}: not a store (no {ARCHIVE_FILE} in it)")
        try:
            if mode == "r":
                file = h5py.File(archive, "r", libver="latest", swmr=True)
            else:
                file = h5py.File(archive, mode, libver="latest")
        except OSError as exc:
            raise StoreError(
                f"{archive}: cannot be opened as HDF5 (truncated or corrupted?): {exc}"
            ) from None
        version = file.attrs.get("format_version")
        if version != FORMAT_VERSION:
            file.close()
            raise StoreError(
                f"{archive}: store format version {version!r}, this taxons reads {FORMAT_VERSION}"
            )
        missing = [
            f"{group}/{name}"
            for group, names in (
                (
                    "archive",
                    ("params", "frames", "latents", "positions", "generation", "score", "metric"),
                ),
                ("history", tuple(HISTORY_FIELDS)),
            )
            for name in names
            if f"{group}/{name}" not in file
        ]
        if missing:
            file.close()
            raise StoreError(f"{archive}: not a complete store: missing dataset /{missing[0]}")
        return cls(path, file)

    @property
    def archive_size(self) -> int:
        return int(self.file["archive/params"].shape[0])

    @property
    def generations_done(self) -> int:
        return int(self.file["history/generation"].shape[0])

    def history(self) -> dict[str, np.ndarray]:
        """Every history column, read whole."""
        return {name: self.file[f"history/{name}"][()] for name in HISTORY_FIELDS}

    def append(self, record: GenerationRecord) -> None:
        """Writes one generation: relabelled latents, new archive rows, then the history row.

        The history row's ``time_store`` is measured here: the time to write and flush
        everything before the history row itself.
        """
        start = time.perf_counter()
        arc = self.file["archive"]
        n, q = self.archive_size, len(record.params)
        if record.relabelled is not None:
            if record.relabelled.shape != (n, arc["latents"].shape[1]):
                raise ValueError(
                    f"relabelled latents {record.relabelled.shape} do not match the archive's "
                    f"{n} rows"
                )
            arc["latents"][:n] = record.relabelled
        rows = {
            "params": record.params,
            "frames": record.frames,
            "latents": record.latents,
            "positions": record.positions,
            "generation": np.full(q, record.history["generation"], dtype=np.int32),
            "score": record.score,
            "metric": np.full(q, record.metric, dtype=np.int8),
        }
        for name, values in rows.items():
            ds = arc[name]
            ds.resize(n + q, axis=0)
            ds[n:] = values
        self.file.flush()
        history = {**record.history, "time_store": time.perf_counter() - start}
        hist = self.file["history"]
        g = self.generations_done
        for name in HISTORY_FIELDS:
            ds = hist[name]
            ds.resize(g + 1, axis=0)
            ds[g] = history[name]
        self.file.flush()

    def summary(self) -> dict[str, float | int]:
        """The run's state: generation, evaluations, archive size and coverage."""
        g = self.generations_done
        hist = self.file["history"]
        return {
            "generation": g,
            "evaluations": int(hist["evaluations"][g - 1]) if g else 0,
            # from the history row, so a reader racing the writer sees one generation's figures
            "archive_size": int(hist["archive_size"][g - 1]) if g else 0,
            "coverage": float(hist["coverage"][g - 1]) if g else 0.0,
        }

    def close(self) -> None:
        if self.file.id.valid:
            self.file.close()

    def __enter__(self) -> Store:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
