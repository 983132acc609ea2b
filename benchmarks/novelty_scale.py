"""Novelty at scale: 100 queries, k = 15, against archives of 1e4, 1e5 and 1e6 10-D
descriptors, with ``taxons.search.novelty`` (a scipy cKDTree built per call, as the search
does each generation), the tree's query alone (built once), and a plain NumPy brute force,
all in the same run and checked to agree.

    .venv/bin/python -m benchmarks.novelty_scale [--sizes 10000 100000 1000000]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from scipy.spatial import cKDTree

from taxons.search import novelty

K, QUERIES, DIM = 15, 100, 10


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
    print(f"{'archive':>9} {'brute force':>12} {'novelty()':>18} {'tree query only':>18}")
    for n in args.sizes:
        reference = rng.normal(size=(n + QUERIES, DIM))
        queries = reference[-QUERIES:]  # the population is part of the reference set
        t_brute, brute = timed(brute_force, queries, reference, K)
        t_ours, ours = timed(novelty, queries, reference, K)
        tree = cKDTree(reference)
        t_query, _ = timed(tree.query, queries, k=K + 1)
        np.testing.assert_allclose(ours, brute, rtol=1e-6)
        print(
            f"{n:>9,} {t_brute * 1e3:>12.1f} {t_ours * 1e3:>10.1f} ({t_ours / t_brute:4.2f})"
            f" {t_query * 1e3:>10.2f} ({t_query / t_brute:5.3f})"
        )


if __name__ == "__main__":
    main()
