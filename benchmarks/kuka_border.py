"""Where a kuka archive's cubes end, and what an episode costs, with and without the early end at
the table region's border (the ``stop_at_border`` option).

    .venv/bin/python -m benchmarks.kuka_border STORE [--policies 40] [--from-generation 600]

Replays policies drawn (seed 0) from the store's archive, among those that entered it at
``--from-generation`` or later, once with the stop and once without, each in one process.
Each replay's cube ends inside the region, past it but still on the table, or fallen (below
the table top by more than 0.1 m: the scene has no floor).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import h5py
import numpy as np

from taxons.envs.kuka import TABLE_REGION, Kuka

PLACES = ("inside", "past the region, on the table", "fallen off")


def replay(params: np.ndarray, stop_at_border: bool) -> tuple[np.ndarray, list[str]]:
    """Seconds of each episode and where its cube ended."""
    import pybullet

    env = Kuka(stop_at_border=stop_at_border)
    env.rollout(params[:1])  # connects, so that no timing holds the start-up
    (lo_x, hi_x), (lo_y, hi_y) = TABLE_REGION
    seconds, places = [], []
    for policy in params:
        start = time.perf_counter()
        final, _ = env.rollout(policy[None])
        seconds.append(time.perf_counter() - start)
        z = pybullet.getBasePositionAndOrientation(env._cube, physicsClientId=env._client)[0][2]
        x, y = final[0]
        inside = lo_x <= x <= hi_x and lo_y <= y <= hi_y
        places.append(PLACES[2] if z < -0.1 else PLACES[0] if inside else PLACES[1])
    env.close()
    return np.array(seconds), places


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("store", type=Path)
    parser.add_argument("--policies", type=int, default=40)
    parser.add_argument("--from-generation", type=int, default=0)
    args = parser.parse_args()
    with h5py.File(args.store / "archive.h5", "r", locking=False, swmr=True) as f:
        generation = f["archive/generation"][:]
        params = f["archive/params"][:]
    pool = np.flatnonzero(generation >= args.from_generation)
    n = min(args.policies, len(pool))
    chosen = np.sort(np.random.default_rng(0).choice(pool, n, replace=False))
    print(f"{args.store}: {n} archived policies of generation {args.from_generation} or later")
    for stop in (True, False):
        seconds, places = replay(params[chosen], stop)
        shares = ", ".join(f"{p} {places.count(p) / n:.0%}" for p in PLACES)
        print(
            f"stop_at_border={str(stop).lower():5}  {seconds.mean():.3f} s an episode "
            f"(median {np.median(seconds):.3f}); cube {shares}"
        )


if __name__ == "__main__":
    main()
