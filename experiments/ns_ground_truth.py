"""A diagnostic: novelty search on the ground-truth final (x, y) in the maze, from the same
parts as TAXONS (``mutate``, ``novelty``, ``select``), with no autoencoder.

    .venv/bin/python -m experiments.ns_ground_truth --generations 300 --seed 0

It separates the search and the simulator from the learnt outcome space: if this covers the
maze well and TAXONS does not, the outcome space is what falls short. (The full NS baseline,
with its store and campaign, is issue 5's.)
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from taxons.core.coverage import coverage
from taxons.core.job import Job
from taxons.core.search import mutate, novelty, select
from taxons.envs.maze import HardMaze


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--generations", type=int, default=300)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    s = Job(name="ns").search
    env = HardMaze()
    init, mutation = (np.random.default_rng(x) for x in np.random.SeedSequence(args.seed).spawn(2))
    population = env.initial_params(init, s.population)
    archive = np.zeros((0, 2))
    start = time.perf_counter()
    for g in range(args.generations):
        population = mutate(
            population,
            mutation,
            rate=s.mutation_rate,
            sigma=s.mutation_sigma,
            limit=env.spec.param_limit,
        )
        outcome = env.evaluate(population).positions.astype(np.float64)
        scores = novelty(outcome, np.concatenate([archive, outcome]), s.novelty_k)
        best, worst = select(scores, s.archive_per_generation)
        archive = np.concatenate([archive, outcome[best]])
        population[worst] = population[best]
        if (g + 1) % 100 == 0 or g + 1 == args.generations:
            print(
                f"generation {g + 1}: archive {len(archive)}, "
                f"coverage {coverage(archive, env.spec.bounds):.2f}% "
                f"({time.perf_counter() - start:.0f} s)",
                flush=True,
            )


if __name__ == "__main__":
    main()
