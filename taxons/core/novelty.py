"""Novelty: the mean distance of an outcome descriptor to its k nearest neighbours.

:func:`novelty` builds a k-d tree over the whole reference set on every call, which is what a
generation needs at the paper's archive sizes (5000 rows: about a millisecond). At a million
rows the build alone takes most of a second, so :class:`NoveltyIndex` keeps the tree between
generations: the archive only grows (Q rows a generation) except when a training re-encodes
it, so the tree covers the archive as it was at its last build and the rows added since, with
the current population, go to a small tree built per call. The k nearest of each query are
then the k nearest of the two trees' answers together.

Both trees are scipy's ``cKDTree``, which computes every distance the same way whatever tree
holds the row, so the index gives the same novelty as :func:`novelty` to the bit (tested), and
a run's selections do not depend on when the big tree was last rebuilt (after a resume, say).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

__all__ = ["NoveltyIndex", "novelty"]

#: archive rows from which the default is to query with every core
THREADS_FROM = 100_000


def novelty(descriptors: np.ndarray, reference: np.ndarray, k: int) -> np.ndarray:
    """Novelty of each row of ``descriptors``: mean Euclidean distance to its ``k`` nearest rows
    of ``reference``, itself excluded.

    Every descriptor must also be a row of ``reference`` (the paper's reference set is the
    archive plus the current population). Its own row is at distance 0, so the k + 1 nearest
    are taken and the nearest dropped; when another row is identical, dropping either gives the
    same distances. With fewer than k other rows, the mean is over all of them.
    """
    descriptors = np.asarray(descriptors, dtype=np.float64)
    reference = np.asarray(reference, dtype=np.float64)
    neighbours = min(k + 1, len(reference))
    if neighbours < 2:
        return np.zeros(len(descriptors))
    distances, _ = cKDTree(reference).query(descriptors, k=neighbours)
    return distances[:, 1:].mean(axis=1)


class NoveltyIndex:
    """Novelty of a population against a growing archive, with the archive's tree kept.

    Args:
        k: neighbours per query.
        rebuild_after: rows added to the archive since the big tree's build that make the
            next call rebuild it (they are searched in the per-call tree until then).
        workers: threads for the tree queries (``-1``: all cores); the answers do not depend
            on it. By default one thread below 100,000 archived rows and all cores above:
            for small archives the threads cost more than they save, the more so right
            after the autoencoder's inference, whose OpenMP threads still spin for a while
            (measured in a full maze run: 4.8 ms a generation with all cores, 1.3 with one).

    The archive passed to :meth:`novelty` must keep the rows the tree was built from
    unchanged; after anything rewrites them (a training re-encodes the archive) call
    :meth:`invalidate`. Only the row count is checked, not the values.
    """

    def __init__(self, *, k: int, rebuild_after: int = 16_384, workers: int | None = None):
        self.k = k
        self.rebuild_after = rebuild_after
        self.workers = workers
        self._tree: cKDTree | None = None
        self._built = False
        self._indexed = 0
        #: how many times the archive's tree was built
        self.builds = 0

    def invalidate(self) -> None:
        """Forgets the tree: the next call builds it from the archive it is given."""
        self._tree, self._built, self._indexed = None, False, 0

    def novelty(self, descriptors: np.ndarray, archive: np.ndarray) -> np.ndarray:
        """Novelty of each row of ``descriptors`` against ``archive`` and ``descriptors``
        together, itself excluded: the same as ``novelty(descriptors, concat(archive,
        descriptors), k)``."""
        descriptors = np.asarray(descriptors, dtype=np.float64)
        # not converted as a whole: at a million rows that copy alone would cost 30 ms a call
        archive = np.asarray(archive)
        if len(archive) < self._indexed:
            raise ValueError(
                f"the archive shrank from {self._indexed} to {len(archive)} rows; "
                "call invalidate() after rewriting it"
            )
        neighbours = min(self.k + 1, len(archive) + len(descriptors))
        if neighbours < 2:
            return np.zeros(len(descriptors))
        if not self._built or len(archive) - self._indexed > self.rebuild_after:
            self._tree = cKDTree(archive.astype(np.float64)) if len(archive) else None
            self._built, self._indexed = True, len(archive)
            self.builds += 1
        recent = np.concatenate([archive[self._indexed :].astype(np.float64), descriptors])
        found = [self._query(cKDTree(recent), descriptors, min(neighbours, len(recent)))]
        if self._tree is not None:
            found.append(self._query(self._tree, descriptors, min(neighbours, self._indexed)))
        distances = np.sort(np.concatenate(found, axis=1), axis=1)[:, :neighbours]
        return distances[:, 1:].mean(axis=1)

    def _query(self, tree: cKDTree, queries: np.ndarray, k: int) -> np.ndarray:
        workers = self.workers
        if workers is None:
            workers = -1 if self._indexed >= THREADS_FROM else 1
        distances, _ = tree.query(queries, k=k, workers=workers)
        return distances.reshape(len(queries), k)
