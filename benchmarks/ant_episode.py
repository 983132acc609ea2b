"""The ant's episode stopped at its end against one uninterrupted C rollout of every step (how
taxons rolled the ant out before), in the same process, on the same policies.

    .venv/bin/python -m benchmarks.ant_episode [--policies 60] [--store STORE]

Policies: random ones (the first generation's), and with ``--store`` an ant run's last
archived ones (what a search evaluates late, when more gaits reach the border). For each set it
prints the share of episodes that end at the border, the rate of both ways and their ratio,
whether the final states are equal to the bit, and the rate for other segment lengths.
"""

from __future__ import annotations

import argparse
import time

import mujoco
import mujoco.rollout
import numpy as np

import taxons.envs.ant as ant_module
from taxons.envs.ant import ARENA, Ant, dmp_controls


def uninterrupted(env: Ant, params: np.ndarray) -> np.ndarray:
    """Final states the old way: every step of every episode in one C rollout, the end found
    afterwards."""
    n = len(params)
    controls = np.repeat(dmp_controls(params, env.steps), env.frame_skip, axis=1)
    states, _ = mujoco.rollout.rollout(
        env.model,
        env.data,
        np.tile(env.initial_state, (n, 1)),
        controls,
        initial_warmstart=np.zeros((n, env.model.nv)),
    )
    states = states[:, env.frame_skip - 1 :: env.frame_skip]
    out = np.any(np.abs(states[:, :, 1:3]) >= ARENA, axis=2)
    end = np.where(out.any(axis=1), out.argmax(axis=1), env.steps - 1)
    return states[np.arange(n), end]


def timed(fn, *args) -> tuple[float, np.ndarray]:
    start = time.perf_counter()
    result = fn(*args)
    return time.perf_counter() - start, result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policies", type=int, default=60)
    parser.add_argument("--store", default=None)
    args = parser.parse_args()
    env = Ant()
    sets = {"random": env.initial_params(np.random.default_rng(0), args.policies)}
    if args.store:
        from taxons.io.store import Store

        with Store.open(args.store) as store:
            params = store.archive()["params"]
        sets[f"last archived of {args.store}"] = params[-args.policies :]
    env.rollout(sets["random"][:2])  # warm up
    print(f"{args.policies} policies x {env.steps} control steps, one thread")
    for name, params in sets.items():
        old_s, old = timed(uninterrupted, env, params)
        new_s, (new, _) = timed(env.rollout, params)
        ended = np.mean(np.abs(new[:, 1:3]).max(axis=1) >= ARENA)
        print(
            f"{name}: {100 * ended:.0f} % end at the border; uninterrupted "
            f"{len(params) / old_s:.2f} evals/s, stopped at the end {len(params) / new_s:.2f} "
            f"evals/s: {old_s / new_s:.2f}x; final states equal: {np.array_equal(old, new)}"
        )
        rates = []
        for segment in (10, 25, 50, 100):
            ant_module.SEGMENT = segment
            seconds, _ = timed(env.rollout, params)
            rates.append(f"{segment}: {len(params) / seconds:.2f}")
        ant_module.SEGMENT = 25
        print(f"  evals/s by segment length (control steps): {', '.join(rates)}")


if __name__ == "__main__":
    main()
