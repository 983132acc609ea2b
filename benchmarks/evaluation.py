"""Maze evaluation throughput: the evaluator pool with 1 and 2 workers against the simulator
stepping the same episodes in this process with nothing else (the baseline).

    .venv/bin/python -m benchmarks.evaluation [--policies 100] [--repeats 10] [--steps 2000]

Every figure is printed as evaluations/s and as a ratio to the baseline measured in the same
run: the machines these run on are noisy, ratios less so.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from taxons.maze import HardMaze
from taxons.pool import EvaluatorPool


def rate(evaluate, params: np.ndarray, repeats: int) -> float:
    evaluate(params)  # warm-up: compilation, worker start
    start = time.perf_counter()
    for _ in range(repeats):
        evaluate(params)
    return repeats * len(params) / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policies", type=int, default=100)
    parser.add_argument("--repeats", type=int, default=10)
    parser.add_argument("--steps", type=int, default=2000)
    args = parser.parse_args()
    env = HardMaze(steps=args.steps)
    params = env.initial_params(np.random.default_rng(0), args.policies)
    baseline = rate(env.evaluate, params, args.repeats)
    rows = [("in-process, 1 core (baseline)", baseline)]
    for workers in sorted({1, min(2, os.cpu_count() or 1)}):
        with EvaluatorPool(
            environment="maze", options={"steps": args.steps}, workers=workers
        ) as pool:
            rows.append(
                (
                    f"pool, {workers} worker{'s' * (workers > 1)}",
                    rate(pool.evaluate, params, args.repeats),
                )
            )
    print(f"maze, {args.policies} policies x {args.steps} steps, {args.repeats} repeats")
    print(f"{'evaluator':32} {'evals/s':>10} {'ratio':>7}")
    for name, value in rows:
        print(f"{name:32} {value:10.0f} {value / baseline:7.2f}")


if __name__ == "__main__":
    main()
