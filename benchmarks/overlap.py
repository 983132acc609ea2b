"""Does training the autoencoder beside the search (the paper's Figure 1) shorten a run here?

    .venv/bin/python -m benchmarks.overlap [--generations 30] [--workers 2]

One training cycle of the maze at the paper's settings, timed two ways in the same run:

- sequential (what taxons does): the training (3000 buffered frames, 5 epochs), then the next
  30 generations (mutate, evaluate on the pool, describe, novelty) with the new network;
- overlapped (a reproducible form of Figure 1): the training runs in a thread on a copy of the
  network while the same 30 generations are described by the network from before it; the new
  weights would be swapped in after a fixed number of generations, so the run stays
  reproducible whatever the timing.

The wall time of the overlapped cycle against the sequential one says whether overlapping
pays on this machine's cores.
"""

from __future__ import annotations

import argparse
import copy
import os
import threading
import time

import numpy as np

from taxons.core.autoencoder import Autoencoder
from taxons.core.novelty import NoveltyIndex
from taxons.core.search import mutate
from taxons.envs.maze import HardMaze
from taxons.run.pool import EvaluatorPool

M, Q, K, BUFFER, EPOCHS = 100, 5, 15, 3000, 5


def generations(pool, ae, population, archive, count, rng) -> np.ndarray:
    index = NoveltyIndex(k=K)
    for _ in range(count):
        population = mutate(population, rng, rate=0.2, sigma=0.05, limit=5.0)
        outcome = pool.evaluate(population)
        latents, _ = ae.describe(outcome.frames)
        scores = index.novelty(latents, archive)
        best = np.argsort(-scores, kind="stable")[:Q]
        archive = np.concatenate([archive, latents[best]])
    return archive


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--generations", type=int, default=30)
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    args = parser.parse_args()
    with EvaluatorPool(environment="maze", options={"steps": 2000}, workers=args.workers) as pool:
        rng, maze = np.random.default_rng(0), HardMaze()
        population = maze.initial_params(rng, M)
        buffer = np.concatenate(
            [pool.evaluate(maze.initial_params(rng, M)).frames for _ in range(BUFFER // M)]
        )
        base = Autoencoder(seed=0, device="cpu", precision="fp32")
        base.train(buffer[:256], epochs=1, rng=np.random.default_rng(0))  # warm-up
        archive = base.encode(buffer[:500])

        def cycle(overlap: bool) -> float:
            ae = copy.deepcopy(base)
            start = time.perf_counter()
            if overlap:
                frozen = copy.deepcopy(ae)
                trainer = threading.Thread(
                    target=ae.train,
                    args=(buffer,),
                    kwargs={"epochs": EPOCHS, "rng": np.random.default_rng(1)},
                )
                trainer.start()
                generations(
                    pool, frozen, population, archive, args.generations, np.random.default_rng(2)
                )
                trainer.join()
            else:
                ae.train(buffer, epochs=EPOCHS, rng=np.random.default_rng(1))
                generations(
                    pool, ae, population, archive, args.generations, np.random.default_rng(2)
                )
            return time.perf_counter() - start

        results = {"sequential": [], "overlapped": []}
        for _ in range(2):  # interleaved, so a drift in the machine's speed hits both
            results["sequential"].append(cycle(False))
            results["overlapped"].append(cycle(True))
    seq = min(results["sequential"])
    print(
        f"one training ({BUFFER} frames x {EPOCHS} epochs) and {args.generations} generations "
        f"of {M}, {args.workers} workers; best of 2, interleaved"
    )
    for name, values in results.items():
        best = min(values)
        print(f"{name:12} {best:8.2f} s  ({best / seq:4.2f}x sequential)")


if __name__ == "__main__":
    main()
