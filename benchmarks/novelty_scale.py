"""Novelty at scale: 100 queries, k = 15, against archives of 1e4, 1e5 and 1e6 10-D
descriptors, with ``taxons.core.novelty.novelty`` (a scipy cKDTree built per call), the cKDTree's
query alone (built once, one thread), :class:`taxons.core.novelty.NoveltyIndex` as the search uses
it (the archive's tree kept; the archive grows by Q = 5 rows a call, as in a generation) and a
plain NumPy brute force, all in the same run and checked to agree.

    .venv/bin/python -m benchmarks.novelty_scale [--sizes 10000 100000 1000000]
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
from scipy.spatial import cKDTree

from taxons.core.novelty import THREADS_FROM, NoveltyIndex, novelty

K, QUERIES, DIM, Q = 15, 100, 10, 5
GENERATIONS = 30


def brute_force(queries: np.ndarray, reference: np.ndarray, k: int) -> np.ndarray:
    out = np.empty(len(queries))
    ref_sq = (reference**2).sum(axis=1)
    for start in range(0, len(queries), 10):
        q = queries[start : start + 10]
        d2 = ref_sq[None, :] - 2.0 * q @ reference.T + (q**2).sum(axis=1)[:, None]
        nearest = np.partition(np.maximum(d2, 0.0), k, axis=1)[:, : k + 1]
        nearest.sort(axis=1)
        out[start : start + 10] = np.sqrt(nearest[:, 1:]).mean(axis=1)  # drop itself
    return out


def timed(fn, *args, repeats: int = 3, **kwargs) -> tuple[float, np.ndarray]:
    best, result = float("inf"), None
    for _ in range(repeats):
        start = time.perf_counter()
        result = fn(*args, **kwargs)
        best = min(best, time.perf_counter() - start)
    return best, result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[10_000, 100_000, 1_000_000])
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    print(f"{QUERIES} queries, k={K}, {DIM}-D; best of 3; ms (ratio to brute force)")
    print(
        f"{'archive':>9} {'brute force':>12} {'novelty()':>18} {'cKDTree query':>18} "
        f"{'NoveltyIndex':>18} {'its first call':>15}"
    )
    for n in args.sizes:
        archive = rng.normal(size=(n, DIM)).astype(np.float32)
        queries = rng.normal(size=(QUERIES, DIM)).astype(np.float32)
        reference = np.concatenate([archive, queries]).astype(np.float64)
        t_brute, brute = timed(brute_force, queries.astype(np.float64), reference, K)
        t_ours, ours = timed(novelty, queries, reference, K)
        tree = cKDTree(reference)
        t_query, _ = timed(tree.query, queries, k=K + 1)
        np.testing.assert_allclose(ours, brute, rtol=1e-6)
        # the search's use: the first call builds the tree, then each generation adds Q rows
        index = NoveltyIndex(k=K)
        start = time.perf_counter()
        first = index.novelty(queries, archive)
        t_first = time.perf_counter() - start
        assert np.array_equal(first, ours)
        calls = []
        for _ in range(GENERATIONS):
            archive = np.concatenate([archive, queries[:Q]])
            queries = rng.normal(size=(QUERIES, DIM)).astype(np.float32)
            start = time.perf_counter()
            index.novelty(queries, archive)
            calls.append(time.perf_counter() - start)
        t_index = float(np.median(calls))
        last = novelty(queries, np.concatenate([archive, queries]), K)
        assert np.array_equal(index.novelty(queries, archive), last)
        print(
            f"{n:>9,} {t_brute * 1e3:>12.1f} {t_ours * 1e3:>10.1f} ({t_ours / t_brute:4.2f})"
            f" {t_query * 1e3:>10.2f} ({t_query / t_brute:5.3f})"
            f" {t_index * 1e3:>10.2f} ({t_index / t_brute:5.3f}) {t_first * 1e3:>12.1f}"
        )
    print(
        f"NoveltyIndex: median of {GENERATIONS} calls; its queries use one thread below "
        f"{THREADS_FROM:,} archived rows, {os.cpu_count()} from there"
    )


if __name__ == "__main__":
    main()
