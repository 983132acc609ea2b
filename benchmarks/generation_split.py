"""Where a generation's time goes, read from a finished store's history.

    .venv/bin/python -m benchmarks.generation_split store/maze

Prints, for each part of a generation (evaluation, autoencoder, novelty and selection, store
writes, the rest), the total seconds and its share of the run's wall time, and the same for
the generations without an autoencoder training.
"""

from __future__ import annotations

import sys

import numpy as np

from taxons.store import Store

PARTS = ("time_evaluate", "time_autoencoder", "time_novelty", "time_store", "time_checkpoint")


def main() -> None:
    with Store.open(sys.argv[1]) as store:
        h = store.history()
    wall = np.diff(np.concatenate([[0.0], h["wall_time"]]))
    trained = ~np.isnan(h["ae_loss"])
    print(f"{len(wall)} generations, {trained.sum()} trainings, wall {h['wall_time'][-1]:.1f} s")
    print(f"{'part':18} {'all gens (s)':>12} {'share':>7} {'no-train gens: median ms':>26}")
    for name in PARTS:
        part = h[name]
        print(
            f"{name[5:]:18} {part.sum():12.1f} {part.sum() / wall.sum():7.1%} "
            f"{1000 * np.median(part[~trained]):26.2f}"
        )
    rest = wall - sum(h[n] for n in PARTS)
    print(
        f"{'other':18} {rest.sum():12.1f} {rest.sum() / wall.sum():7.1%} "
        f"{1000 * np.median(rest[~trained]):26.2f}"
    )
    print(f"{'generation':18} {wall.sum():12.1f} {1:7.1%} {1000 * np.median(wall[~trained]):26.2f}")


if __name__ == "__main__":
    main()
