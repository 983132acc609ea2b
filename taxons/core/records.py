"""The data contracts between the search and whoever keeps its results, defined once.

- the store's columns (:data:`ARCHIVE_COLUMNS`, the history's :class:`GenerationHistory`,
  :data:`BUFFER_COLUMN`): name, dtype, shape, what each holds and its units, from which the
  store makes its datasets and their attributes, and its docs their table
  (:func:`schema_table`);
- what a generation hands over: its archived rows and one typed history row
  (:class:`GenerationRecord`, :class:`GenerationHistory`) and what it reports
  (:class:`GenerationReport`);
- the search's whole state between generations (:class:`Checkpoint`).

The search builds them and writes nothing; the store and ``taxons.io.checkpoint`` write them.
Below the search and the storage code alike and free of torch and h5py, so that the algorithm
imports no storage code and a reader of the records imports no network.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

from taxons.envs.environment import FRAME_SHAPE

__all__ = [
    "ARCHIVE_COLUMNS",
    "Archive",
    "BUFFER_COLUMN",
    "HISTORY_COLUMNS",
    "HISTORY_FIELDS",
    "Checkpoint",
    "Column",
    "GenerationHistory",
    "GenerationRecord",
    "GenerationReport",
    "autoencoder_file",
    "schema_table",
]


@dataclass(frozen=True)
class Column:
    """One dataset of the store.

    Attributes:
        dtype: numpy dtype name.
        shape: the shape of one row; a letter stands for a size the run sets (P parameters, L
            descriptor width, M population).
        description: what each row holds (written into the dataset's ``description``
            attribute, so a store explains itself to h5py, HDFView or h5dump).
        units: the values' units (its ``units`` attribute).
    """

    dtype: str
    shape: tuple[int | str, ...]
    description: str
    units: str


#: ``/archive``: one row per archived policy, in the order they were archived
ARCHIVE_COLUMNS: dict[str, Column] = {
    "params": Column(
        "float32", ("P",), "each archived policy's parameters, in archive order", "genes"
    ),
    "frames": Column(
        "uint8", FRAME_SHAPE, "each archived policy's final frame, (row, 64, 64, RGB)", "0-255"
    ),
    "latents": Column(
        "float32",
        ("L",),
        "outcome descriptors: the current autoencoder's code of each frame (autoencoder "
        "methods, rewritten after every training), (x, y) for ns, the parameters for pns",
        "code units",
    ),
    "positions": Column(
        "float32",
        (2,),
        "ground-truth final (x, y), never seen by the search but ns; NaN without one",
        "world units (maze: 600 x 600, y down; ant and kuka: m)",
    ),
    "generation": Column(
        "int32", (), "generation the policy was archived in, from 0", "generation"
    ),
    "score": Column(
        "float32", (), "the novelty, surprise or random score it was selected with", "score"
    ),
    "metric": Column("int8", (), "the metric it was selected with (attrs metric_names)", "index"),
}


def _column(dtype: str, description: str, units: str, default=None):
    column = {"column": Column(dtype, (), description, units)}
    if default is None:
        return field(metadata=column)
    return field(default=default, metadata=column)


@dataclass(frozen=True)
class GenerationHistory:
    """One generation's row of the run's history (``/history`` in ``archive.h5``); each field
    is a column, whose dtype, description and units are in its metadata
    (:data:`HISTORY_COLUMNS`)."""

    generation: int = _column(
        "int32", "0, 1, ...: its length counts complete generations", "generation"
    )
    coverage: float = _column(
        "float64", "share of the coverage grid's cells holding an archived position", "%"
    )
    """NaN without ground truth."""
    archive_size: int = _column("int64", "archived policies after the generation", "policies")
    metric: int = _column("int8", "the metric the generation selected with", "index")
    """An index into ``methods.METRIC_NAMES``."""
    evaluations: int = _column("int64", "episodes run so far", "episodes")
    """Over every session."""
    ae_loss: float = _column(
        "float64", "last epoch's mean reconstruction loss when trained, else NaN", "MSE"
    )
    wall_time: float = _column(
        "float64", "search time since the run started, over every session", "s"
    )
    time_evaluate: float = _column("float64", "time evaluating the population", "s")
    time_autoencoder: float = _column(
        "float64", "time describing frames, training and re-encoding", "s"
    )
    time_novelty: float = _column(
        "float64", "time on novelty, the metric choice and selection", "s"
    )
    time_store: float = _column(
        "float64", "time writing, flushing and fsync'ing the generation", "s", 0.0
    )
    """The store fills it in."""
    time_checkpoint: float = _column("float64", "time writing the checkpoint after it", "s", 0.0)
    """The store fills it in."""
    faults: int = _column("int64", "worker faults recovered during the generation", "faults", 0)


#: ``/history``: the history's columns, in the order of GenerationHistory's fields
HISTORY_COLUMNS: dict[str, Column] = {
    f.name: f.metadata["column"] for f in fields(GenerationHistory)
}

#: ``/buffer/frames``: the autoencoder's training buffer, ``buffer_slots`` rows of M frames
BUFFER_COLUMN = Column(
    "uint8",
    ("M", *FRAME_SHAPE),
    "the autoencoder's training buffer: generation g's frames in slot g mod 2I",
    "0-255",
)

#: the history's columns and their dtypes
HISTORY_FIELDS: dict[str, str] = {name: c.dtype for name, c in HISTORY_COLUMNS.items()}


class Archive:
    """The repertoire in memory (the store holds the same rows on disk).

    Rows are appended a generation at a time into arrays that grow by doubling, so that no
    generation copies the archive: :attr:`params`, :attr:`frames`, :attr:`positions` and
    :attr:`latents` are views of the rows so far. A view stays valid and unchanged while rows
    are appended (appends write past it, a growth copies into new arrays); :meth:`relabel`
    gives the latents new arrays, so a view taken before it keeps the old codes.

    Args:
        descriptor_dim: the latent codes' width (L), for an archive still empty.
    """

    def __init__(self, *, descriptor_dim: int):
        self._n = 0
        self._params = np.zeros((0, 0), np.float32)
        self._frames = np.zeros((0, *FRAME_SHAPE), np.uint8)
        self._positions = np.zeros((0, 2), np.float32)
        self._latents = np.zeros((0, descriptor_dim), np.float32)
        self._typed = False

    @classmethod
    def of(
        cls, *, params: np.ndarray, frames: np.ndarray, positions: np.ndarray, latents: np.ndarray
    ) -> Archive:
        """An archive holding these rows (a restored run's), copied."""
        archive = cls(descriptor_dim=latents.shape[1])
        if len(params):
            archive.append(params=params, frames=frames, positions=positions, latents=latents)
        return archive

    def __len__(self) -> int:
        return self._n

    @property
    def params(self) -> np.ndarray:
        """(N, P) every archived policy's parameters, in archive order."""
        return self._params[: self._n]

    @property
    def frames(self) -> np.ndarray:
        """(N, 64, 64, 3) their final frames."""
        return self._frames[: self._n]

    @property
    def positions(self) -> np.ndarray:
        """(N, 2) their ground-truth final positions."""
        return self._positions[: self._n]

    @property
    def latents(self) -> np.ndarray:
        """(N, L) their outcome descriptors under the current descriptor."""
        return self._latents[: self._n]

    def append(
        self, *, params: np.ndarray, frames: np.ndarray, positions: np.ndarray, latents: np.ndarray
    ) -> None:
        """Adds rows (one generation's archived policies), copied."""
        q = len(params)
        if not (len(frames) == len(positions) == len(latents) == q):
            raise ValueError(
                f"rows of unequal length: {q} params, {len(frames)} frames, "
                f"{len(positions)} positions, {len(latents)} latents"
            )
        if not self._typed:
            # the first rows set each column's dtype and width, as a concatenation would
            self._params = np.zeros((0, *params.shape[1:]), params.dtype)
            self._frames = np.zeros((0, *frames.shape[1:]), frames.dtype)
            self._positions = np.zeros((0, *positions.shape[1:]), positions.dtype)
            self._typed = True
        end = self._n + q
        if end > len(self._params):
            capacity = max(end, 2 * len(self._params), 64)
            self._params = _grown(self._params, capacity, self._n)
            self._frames = _grown(self._frames, capacity, self._n)
            self._positions = _grown(self._positions, capacity, self._n)
            self._latents = _grown(self._latents, capacity, self._n)
        self._params[self._n : end] = params
        self._frames[self._n : end] = frames
        self._positions[self._n : end] = positions
        self._latents[self._n : end] = latents
        self._n = end

    def relabel(self, latents: np.ndarray) -> None:
        """Replaces every archived latent code (after the descriptor changed: a training)."""
        if len(latents) != self._n:
            raise ValueError(f"{len(latents)} codes for an archive of {self._n} rows")
        fresh = np.zeros((len(self._params), *latents.shape[1:]), np.float32)
        fresh[: self._n] = latents
        self._latents = fresh


def _grown(values: np.ndarray, capacity: int, rows: int) -> np.ndarray:
    out = np.zeros((capacity, *values.shape[1:]), values.dtype)
    out[:rows] = values[:rows]
    return out


@dataclass(frozen=True)
class GenerationReport:
    """What a generation reports for display (progress bar, recording)."""

    generation: int
    metric: int
    archive_size: int
    evaluations: int
    coverage: float
    ae_loss: float
    seconds: float
    #: whether the generation's training was undone by the divergence guard (its loss is
    #: ``ae_loss``; the network kept is the one before it)
    ae_undone: bool = False
    #: the generation's population: its final frames, and its novelty and surprise where the
    #: method computes them (None otherwise); for display, not copied
    frames: np.ndarray | None = None
    novelty: np.ndarray | None = None
    surprise: np.ndarray | None = None


@dataclass(frozen=True)
class GenerationRecord:
    """One generation's additions to the store."""

    params: np.ndarray
    frames: np.ndarray
    latents: np.ndarray
    positions: np.ndarray
    score: np.ndarray
    metric: int
    history: GenerationHistory
    relabelled: np.ndarray | None = None
    """New latent codes of every row archived before this generation (after a training)."""
    buffer_frames: np.ndarray | None = None
    """The whole population's frames, for the training buffer."""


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
        autoencoder_sha256: SHA-256 (hex) of the autoencoder file; empty in a checkpoint
            written before taxons recorded it (its file is then loaded unchecked).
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
    autoencoder_sha256: str = ""


def autoencoder_file(trainings: int) -> str:
    return f"autoencoder-{trainings}.pt"


def schema_table() -> str:
    """The store's datasets as a markdown table (dataset, dtype, shape, what it holds,
    units), as ``docs/store.md`` gives it. N rows of the archive, G generations."""
    lines = [
        "| dataset | dtype | shape | what it holds | units |",
        "| --- | --- | --- | --- | --- |",
    ]
    groups = (
        ("archive", "N", ARCHIVE_COLUMNS),
        ("history", "G", HISTORY_COLUMNS),
        ("buffer", "2I", {"frames": BUFFER_COLUMN}),
    )
    for group, rows, columns in groups:
        for name, c in columns.items():
            shape = ", ".join(str(d) for d in (rows, *c.shape))
            shape = f"({shape},)" if not c.shape else f"({shape})"
            lines.append(
                f"| `/{group}/{name}` | {c.dtype} | {shape} | {c.description} | {c.units} |"
            )
    return "\n".join(lines) + "\n"
