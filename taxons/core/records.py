"""What the search hands to whoever keeps it: each generation's archived rows and one typed row
of history (``GenerationRecord``, ``GenerationHistory``), and its whole state between
generations (``Checkpoint``). The search builds them and writes nothing; the store and
``taxons.io.checkpoint`` write them.

Below the search and the storage code alike, so that the algorithm imports no storage code (no
h5py) and the history's columns are named once, here, for both.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

__all__ = [
    "HISTORY_FIELDS",
    "Checkpoint",
    "GenerationHistory",
    "GenerationRecord",
    "autoencoder_file",
]


def _column(dtype: str, default=None):
    if default is None:
        return field(metadata={"dtype": dtype})
    return field(default=default, metadata={"dtype": dtype})


@dataclass(frozen=True)
class GenerationHistory:
    """One generation's row of the run's history (``/history`` in ``archive.h5``); each field
    is a column, stored with the dtype in its metadata."""

    generation: int = _column("int32")
    """0, 1, ...: the generation this row describes."""
    coverage: float = _column("float64")
    """Percentage of the coverage grid's cells holding an archived position; NaN without
    ground truth."""
    archive_size: int = _column("int64")
    """Archived policies after the generation."""
    metric: int = _column("int8")
    """The metric the generation selected with (``methods.METRIC_NAMES``)."""
    evaluations: int = _column("int64")
    """Episodes run so far, over every session."""
    ae_loss: float = _column("float64")
    """The last epoch's mean reconstruction loss when the generation trained, else NaN."""
    wall_time: float = _column("float64")
    """Search time since the run started, over every session, in seconds."""
    time_evaluate: float = _column("float64")
    """Seconds evaluating the population."""
    time_autoencoder: float = _column("float64")
    """Seconds describing frames, training and re-encoding."""
    time_novelty: float = _column("float64")
    """Seconds on novelty, the metric choice and selection."""
    time_store: float = _column("float64", 0.0)
    """Seconds writing, flushing and fsync'ing the generation (the store fills it in)."""
    time_checkpoint: float = _column("float64", 0.0)
    """Seconds writing the checkpoint after it (the store fills it in)."""
    faults: int = _column("int64", 0)
    """Worker faults recovered during the generation."""


#: the history's columns and their dtypes, in the order of GenerationHistory's fields
HISTORY_FIELDS: dict[str, str] = {f.name: f.metadata["dtype"] for f in fields(GenerationHistory)}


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
