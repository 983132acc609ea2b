"""The ant's physics settings against the standard ant's (RK4, 0.01 s steps, 5 a control step:
the `Ant` class's default), in the same process, through the same C rollout, on the same random
DMP policies: each setting's rate and where the random gaits end.

    .venv/bin/python -m benchmarks.ant_integrator [--policies 200] [--steps 500] [--only 0.025]

The ant is chaotic: any change of the numerics, however small, moves each gait's end by metres
(the median shift per policy is printed), so a setting can only keep the outcomes'
distribution, not each outcome. For each setting the two-sample Kolmogorov-Smirnov p-values of
the final distance from the start and of x and y against the default's are printed, beside
the same test for the default on other random policies (what a sample's own noise gives).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from scipy.stats import ks_2samp

from taxons.envs.ant import ARENA, Ant

SETTINGS = [
    ("rk4 0.01 x5 (standard)", {}),
    ("rk4 0.0125 x4", {"timestep": 0.0125, "frame_skip": 4}),
    ("rk4 0.0167 x3", {"timestep": 0.05 / 3, "frame_skip": 3}),
    ("rk4 0.025 x2", {"timestep": 0.025, "frame_skip": 2}),
    ("rk4 0.05 x1", {"timestep": 0.05, "frame_skip": 1}),
    ("implicitfast 0.01 x5", {"integrator": "implicitfast"}),
    ("implicitfast 0.005 x10", {"integrator": "implicitfast", "timestep": 0.005, "frame_skip": 10}),
    ("euler 0.01 x5", {"integrator": "euler"}),
]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policies", type=int, default=200)
    parser.add_argument("--steps", type=int, default=500)
    parser.add_argument(
        "--only",
        action="append",
        default=[],
        help="run only the settings whose name contains this (repeatable; the default always runs)",
    )
    args = parser.parse_args()
    params = Ant().initial_params(np.random.default_rng(0), args.policies)
    others = Ant().initial_params(np.random.default_rng(1), args.policies)
    results = {}
    chosen = [
        (name, options)
        for i, (name, options) in enumerate(SETTINGS)
        if i == 0 or not args.only or any(text in name for text in args.only)
    ]
    for name, options in chosen:
        env = Ant(steps=args.steps, **options)
        env.rollout(params[:2])
        start = time.perf_counter()
        final, _ = env.rollout(params)
        results[name] = (args.policies / (time.perf_counter() - start), final[:, 1:3])
    base_rate, base = results[SETTINGS[0][0]]
    noise, _ = Ant(steps=args.steps).rollout(others)
    print(f"{args.policies} random policies x {args.steps} control steps, one thread")
    print(
        f"{'setting':24} {'evals/s':>8} {'ratio':>6} {'mean dist':>9} {'at border':>9} "
        f"{'KS p dist':>9} {'x':>6} {'y':>6} {'median shift':>12}"
    )

    def row(name: str, rate: float | None, xy: np.ndarray) -> None:
        d, bd = np.linalg.norm(xy, axis=1), np.linalg.norm(base, axis=1)
        border = np.mean(np.abs(xy).max(axis=1) >= ARENA)
        tests = [ks_2samp(bd, d).pvalue] + [ks_2samp(base[:, i], xy[:, i]).pvalue for i in (0, 1)]
        speed = f"{rate:8.2f} {rate / base_rate:6.2f}" if rate else f"{'':8} {'':6}"
        shift = np.median(np.linalg.norm(xy - base, axis=1)) if rate else float("nan")
        print(
            f"{name:24} {speed} {d.mean():9.2f} {border:9.2f} {tests[0]:9.3f} "
            f"{tests[1]:6.3f} {tests[2]:6.3f} {shift:12.2f}"
        )

    for name, (rate, xy) in results.items():
        row(name, rate, xy)
    row("rk4 default, others", None, noise[:, 1:3])


if __name__ == "__main__":
    main()
