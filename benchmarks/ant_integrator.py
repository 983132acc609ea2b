"""The ant's physics step with RK4 (the standard ant's, taxons's default) against MuJoCo's
Euler and implicitfast integrators, in the same process, through the same C rollout of random
DMP controls.

    .venv/bin/python -m benchmarks.ant_integrator [--policies 20] [--steps 500]

Also prints how far the torsos end from each other under the two integrators, to show the
random gaits are alike in reach, not equal.
"""

from __future__ import annotations

import argparse
import time

import mujoco
import numpy as np

from taxons.ant import Ant


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policies", type=int, default=20)
    parser.add_argument("--steps", type=int, default=500)
    args = parser.parse_args()
    params = Ant().initial_params(np.random.default_rng(0), args.policies)
    results = {}
    for name, integrator in (
        ("Euler", mujoco.mjtIntegrator.mjINT_EULER),
        ("implicitfast", mujoco.mjtIntegrator.mjINT_IMPLICITFAST),
        ("RK4 (taxons)", mujoco.mjtIntegrator.mjINT_RK4),
    ):
        env = Ant(steps=args.steps)
        env.model.opt.integrator = integrator
        env.rollout(params[:2])
        start = time.perf_counter()
        final, _ = env.rollout(params)
        seconds = time.perf_counter() - start
        steps = args.policies * args.steps * env.frame_skip
        results[name] = (steps / seconds, final[:, 1:3])
    base = results["RK4 (taxons)"][0]
    print(f"{args.policies} policies x {args.steps} control steps")
    for name, (rate, final) in results.items():
        reach = np.linalg.norm(final, axis=1).mean()
        print(
            f"{name:16} {rate:10,.0f} physics steps/s  {rate / base:5.2f}x RK4, "
            f"mean final distance from the start {reach:.2f} m"
        )


if __name__ == "__main__":
    main()
