"""The whole TAXONS loop between trainings (mutate, evaluate, describe, score, select) against
the simulator alone, with the surprise computed every generation (before issue 28) and only
in the generations that select by it (now), in the same process on the same pool.

    .venv/bin/python -m benchmarks.loop_rate [--job jobs/maze.toml] [--workers 2]
        [--generations 30]

Both searches run the job's first training interval (so the autoencoder has trained once and
the coin picks novelty or surprise), then ``--generations`` more, of which those without a
training are timed; the evaluations/s are of those generations. The two searches' archives are
compared to the bit.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from taxons.core.job import load_job
from taxons.core.search import Search, SearchState
from taxons.envs.environment import make_environment
from taxons.run.pool import EvaluatorPool


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--job", default="jobs/maze.toml")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--generations", type=int, default=30)
    args = parser.parse_args()
    job = load_job(args.job)
    env = make_environment(job.environment.name, job.environment.options)
    interval = job.autoencoder.train_interval
    population = job.search.population
    print(
        f"{job.name}: TAXONS, population {population}, {args.workers} workers, "
        f"{torch.get_num_threads()} torch threads"
    )
    with EvaluatorPool(
        environment=job.environment.name, options=job.environment.options, workers=args.workers
    ) as pool:
        params = env.initial_params(np.random.default_rng(0), population)
        pool.evaluate(params)
        start = time.perf_counter()
        for _ in range(5):
            pool.evaluate(params)
        sim = 5 * population / (time.perf_counter() - start)
        searches = {}
        for always in (True, False):
            state = SearchState.fresh(job, env.spec, env.initial_params)
            searches[always] = Search(
                job=job,
                spec=env.spec,
                state=state,
                evaluate=pool.evaluate,
                initial_params=env.initial_params,
                always_surprise=always,
            )
            for _ in range(interval):
                searches[always].step()
        seconds = {True: [], False: []}
        metrics = []
        for g in range(args.generations):
            trains = (interval + g + 1) % interval == 0
            for always, search in searches.items():
                start = time.perf_counter()
                _, report = search.step()
                if not trains:
                    seconds[always].append(time.perf_counter() - start)
            if not trains:
                metrics.append(report.metric)
    rate = {k: population * len(v) / sum(v) for k, v in seconds.items()}
    same = all(
        np.array_equal(
            np.concatenate(getattr(searches[True].archive, n)),
            np.concatenate(getattr(searches[False].archive, n)),
        )
        for n in ("params", "positions")
    ) and np.array_equal(searches[True].archive.latents, searches[False].archive.latents)
    print(f"simulator alone (pool): {sim:.0f} evaluations/s")
    print(
        f"whole loop, surprise every generation: {rate[True]:.0f} evaluations/s "
        f"({rate[True] / sim:.2f} of the simulator's)"
    )
    print(
        f"whole loop, surprise where it selects ({metrics.count(1)} of {len(metrics)} "
        f"generations): {rate[False]:.0f} evaluations/s ({rate[False] / sim:.2f}); "
        f"{rate[False] / rate[True]:.2f}x; archives equal: {same}"
    )


if __name__ == "__main__":
    main()
