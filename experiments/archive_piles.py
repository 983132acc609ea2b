"""How an archive spends its policies on the coverage grid: distinct cells, the largest pile.

Coverage counts a cell once, so policies that share a cell add nothing to it; an archive
smaller than the grid can reach at most one cell per policy. This prints, per store, how
many cells the archive fills against how many policies it holds, the largest pile (its
count, the cell's centre and the generations that archived it) and the share of policies
in cells held by more than one. A search that keeps archiving one outcome (for example
surprise on a collapsed code re-picking the frame its network reconstructs worst) shows
as a large pile.

    python -m experiments.archive_piles STORE [STORE ...]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from taxons.core.coverage import coverage_cells, coverage_grid
from taxons.tools.repertoire import Repertoire


def piles(store: Path) -> dict:
    rep = Repertoire(store)
    bounds, grid = np.asarray(rep.bounds), rep.job.coverage.grid
    positions, generation = rep.archive["positions"], rep.archive["generation"]
    counts = coverage_grid(positions, bounds, grid)
    cells = coverage_cells(positions, bounds, grid)
    i, j = np.unravel_index(counts.argmax(), counts.shape)
    in_pile = (cells[:, 0] == i) & (cells[:, 1] == j)
    return {
        "policies": len(positions),
        "cells": int((counts > 0).sum()),
        "largest": int(counts.max()),
        "at": bounds[:, 0] + (np.array([i, j]) + 0.5) / grid * (bounds[:, 1] - bounds[:, 0]),
        "generations": np.unique(generation[in_pile]),
        "shared": float((counts[cells[:, 0], cells[:, 1]] > 1).mean()),
    }


def main(argv: list[str]) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("stores", nargs="+", metavar="STORE")
    argv = parser.parse_args(argv).stores
    print(
        f"{'store':45s} {'policies':>8s} {'cells':>6s} {'shared':>6s} {'largest pile':>12s}"
        "  at, archived in generations"
    )
    for name in argv:
        p = piles(Path(name))
        gens = p["generations"]
        span = f"{gens[0]}-{gens[-1]}" if len(gens) > 1 else f"{gens[0]}"
        at = ", ".join(f"{v:.3g}" for v in p["at"])
        print(
            f"{name:45s} {p['policies']:8d} {p['cells']:6d} {p['shared']:6.2f} "
            f"{p['largest']:12d}  ({at}), {len(gens)} generations in {span}"
        )


if __name__ == "__main__":
    main(sys.argv[1:])
