"""Throughput of the Ray backend against the local pool on this machine, in the same run.

    .venv/bin/python -m benchmarks.ray_backend [--env maze kuka] [--repeats 3]

Both evaluate the same populations with one worker (local) or actor (Ray) per core, after a
warm-up; the outcomes are checked equal. Ray runs on a local instance started here (the same
code path as a cluster's driver, without the network between machines). The ratio says what
Ray's scheduling and object store cost per evaluation; on a cluster, Ray's throughput is this
per-core figure times the cluster's cores.
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

from benchmarks.evaluation import SETUPS  # noqa: E402
from taxons.envs.registry import make_environment
from taxons.run.pool import EvaluatorPool  # noqa: E402
from taxons.run.ray_pool import RayEvaluatorPool  # noqa: E402


def rate(pool, params: np.ndarray, repeats: int) -> tuple[float, object]:
    outcome = pool.evaluate(params)  # warm-up: workers start, kernels compile
    start = time.perf_counter()
    for _ in range(repeats):
        pool.evaluate(params)
    return repeats * len(params) / (time.perf_counter() - start), outcome


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", nargs="+", default=["maze", "kuka"], choices=list(SETUPS))
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    import ray

    workers = os.cpu_count() or 1
    ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)
    print(f"{workers} workers / actors; evaluations/s after a warm-up, {args.repeats} repeats")
    print(f"{'environment':12} {'policies':>8} {'local pool':>11} {'Ray':>9} {'Ray / local':>12}")
    try:
        for name in args.env:
            env_name, options, n = SETUPS[name]
            params = make_environment(env_name, options).initial_params(np.random.default_rng(0), n)
            with EvaluatorPool(environment=env_name, options=options, workers=workers) as pool:
                local, expected = rate(pool, params, args.repeats)
            with RayEvaluatorPool(environment=env_name, options=options, workers=workers) as pool:
                on_ray, got = rate(pool, params, args.repeats)
            assert np.array_equal(got.frames, expected.frames)
            assert np.array_equal(got.positions, expected.positions)
            print(f"{name:12} {n:>8} {local:11.1f} {on_ray:9.1f} {on_ray / local:12.2f}")
    finally:
        ray.shutdown()


if __name__ == "__main__":
    main()
