"""The whole TAXONS loop between trainings (mutate, evaluate, describe, score, select) against
the simulator alone, with the surprise computed every generation (before issue 28) and only
in the generations that select by it (now), in the same process on the same pool.

    .venv/bin/python -m benchmarks.loop_rate [--job jobs/maze.toml] [--workers 2]
        [--generations 30] [--kheperax-python PATH]

Both searches run the job's first training interval (so the autoencoder has trained once and
the coin picks novelty or surprise), then ``--generations`` more, of which those without a
training are timed; the evaluations/s are of those generations. The two searches' archives are
compared to the bit.

With ``--kheperax-python``, the same run then times Kheperax (the JAX re-implementation of
fastsim that QDax uses) in a child process of that interpreter: its default task's scoring
function, jitted, on batches of the population's size and of 1000, with episodes as long as the
job's, and prints both of ours against it. Kheperax needs JAX, which taxons does not, so it
lives in a virtual environment of its own (``.kheperax``, where ``python -m benchmarks
loop-kheperax`` looks); with kheperax 0.2.0, whose QDax 0.5 predates JAX 0.5, this works::

    python -m venv .kheperax && .kheperax/bin/pip install kheperax==0.2.0 \
        jax==0.4.38 jaxlib==0.4.38 flax==0.10.2 chex==0.1.88 optax==0.2.4 \
        orbax-checkpoint==0.10.2

Kheperax's "standard" maze (9 segments inside its border) is not the hard maze's bitmap; its
robot has the same three lasers and two bumpers, and both run the episode to its end.
"""

from __future__ import annotations

import argparse
import subprocess
import time

import numpy as np
import torch

from taxons.core.job import load_job
from taxons.core.search import Search, SearchState
from taxons.envs.registry import make_environment
from taxons.run.pool import EvaluatorPool

#: run by the Kheperax interpreter: argv is episode steps, batch size, timed repeats
KHEPERAX_CHILD = """
import sys, time, jax, jax.numpy as jnp
from kheperax.tasks.config import KheperaxConfig
from kheperax.tasks.main import KheperaxTask
steps, batch, repeats = map(int, sys.argv[1:4])
config = KheperaxConfig.get_default()
config.episode_length = steps
key = jax.random.key(0)
env, policy, scoring = KheperaxTask.create_default_task(config, key)
key, init_key, eval_key = jax.random.split(key, 3)
observations = jnp.zeros((batch, env.observation_size))
params = jax.vmap(policy.init)(jax.random.split(init_key, batch), observations)
scoring = jax.jit(scoring)
jax.block_until_ready(scoring(params, eval_key))  # compiles
start = time.perf_counter()
for _ in range(repeats):
    jax.block_until_ready(scoring(params, eval_key))
print(batch * repeats / (time.perf_counter() - start), jax.__version__)
"""


def kheperax_rate(python: str, steps: int, batch: int, repeats: int = 3) -> tuple[float, str]:
    """Kheperax's evaluations/s and JAX's version, from a child of ``python``."""
    out = subprocess.run(
        [python, "-c", KHEPERAX_CHILD, str(steps), str(batch), str(repeats)],
        capture_output=True,
        text=True,
        check=True,
    ).stdout.split()
    return float(out[-2]), out[-1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--job", default="jobs/maze.toml")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--generations", type=int, default=30)
    parser.add_argument("--kheperax-python", default=None, help="time Kheperax with this Python")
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
            searches[always] = Search.from_job(
                job,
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
    if args.kheperax_python:
        steps = env.steps  # the maze's episode, in simulator steps
        for batch in (population, 1000):
            khep, jax_version = kheperax_rate(args.kheperax_python, steps, batch)
            print(
                f"kheperax (JAX {jax_version}, CPU), batch {batch}, {steps}-step episodes: "
                f"{khep:.0f} evaluations/s; simulator {sim / khep:.1f}x, "
                f"whole loop {rate[False] / khep:.1f}x of it"
            )


if __name__ == "__main__":
    main()
