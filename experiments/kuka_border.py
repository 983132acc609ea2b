"""Where a kuka archive's cubes end, and what an episode costs, with and without the early end at
the table region's border (the ``stop_at_border`` option).

    .venv/bin/python -m experiments.kuka_border STORE [--policies 40] [--from-generation 600]
        [--figure frames.png] [--contacts]

Replays policies drawn (seed 0) from the store's archive, among those that entered it at
``--from-generation`` or later, once with the stop and once without, each in one process.
Each replay's cube ends inside the region, past it but still on the table, or fallen (below
the table top by more than 0.1 m: the scene has no floor). ``--figure`` draws the first
eight replays' final frames, with the stop on the left and without it on the right.
``--contacts`` also counts, over all the steps of each episode (no stop), the contact points
pybullet reports between the arm and the cube and between the cube and the table: contacts
are what the solver's 150 iterations work on, so they are where an episode's cost goes.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import h5py
import numpy as np

from taxons.envs.kuka import TABLE_REGION, Kuka, joint_targets

PLACES = ("inside", "past the region, on the table", "fallen off")


def replay(params: np.ndarray, stop_at_border: bool) -> tuple[np.ndarray, list[str], np.ndarray]:
    """Seconds of each episode (with its final frame), where its cube ended, and the frames."""
    import pybullet

    env = Kuka(stop_at_border=stop_at_border)
    env.rollout(params[:1])  # connects, so that no timing holds the start-up
    (lo_x, hi_x), (lo_y, hi_y) = TABLE_REGION
    seconds, places, frames = [], [], []
    for policy in params:
        start = time.perf_counter()
        outcome = env.evaluate(policy[None])
        seconds.append(time.perf_counter() - start)
        frames.append(outcome.frames[0])
        z = pybullet.getBasePositionAndOrientation(env._cube, physicsClientId=env._client)[0][2]
        x, y = outcome.positions[0]
        inside = lo_x <= x <= hi_x and lo_y <= y <= hi_y
        places.append(PLACES[2] if z < -0.1 else PLACES[0] if inside else PLACES[1])
    env.close()
    return np.array(seconds), places, np.array(frames)


def contacts(params: np.ndarray) -> np.ndarray:
    """Mean contact points a control step (arm-cube, cube-table) of each episode, run to its end."""
    import pybullet

    env = Kuka(stop_at_border=False)
    env.rollout(params[:1])  # connects
    c = env._client
    table = 1  # loaded second, after the arm
    assert pybullet.getBodyInfo(table, physicsClientId=c)[1] == b"table.urdf"
    targets = joint_targets(params, env.limits, env.steps, env.spread)
    counts = np.zeros((len(params), 2))
    for b in range(len(params)):
        env._reset()
        for t in range(env.steps):
            env._control_step(targets[b, t])
            counts[b, 0] += len(pybullet.getContactPoints(env._arm, env._cube, physicsClientId=c))
            counts[b, 1] += len(pybullet.getContactPoints(env._cube, table, physicsClientId=c))
    env.close()
    return counts / env.steps


def montage(left: np.ndarray, right: np.ndarray, path: Path) -> None:
    """Pairs of frames side by side, one pair a row, white gaps, scaled 3x."""
    from PIL import Image

    gap = 4
    rows = [
        np.pad(
            np.concatenate([a, np.full((64, gap, 3), 255, np.uint8), b], axis=1),
            ((0, gap), (0, 0), (0, 0)),
            constant_values=255,
        )
        for a, b in zip(left, right, strict=True)
    ]
    image = np.concatenate(rows, axis=0)
    h, w = image.shape[:2]
    Image.fromarray(image).resize((3 * w, 3 * h), Image.NEAREST).save(path)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("store", type=Path)
    parser.add_argument("--policies", type=int, default=40)
    parser.add_argument("--from-generation", type=int, default=0)
    parser.add_argument("--figure", type=Path, help="a PNG of eight replays' final frames")
    parser.add_argument("--contacts", action="store_true", help="count contact points too")
    args = parser.parse_args()
    with h5py.File(args.store / "archive.h5", "r", locking=False, swmr=True) as f:
        generation = f["archive/generation"][:]
        params = f["archive/params"][:]
    pool = np.flatnonzero(generation >= args.from_generation)
    n = min(args.policies, len(pool))
    chosen = np.sort(np.random.default_rng(0).choice(pool, n, replace=False))
    print(f"{args.store}: {n} archived policies of generation {args.from_generation} or later")
    frames = {}
    for stop in (True, False):
        seconds, places, frames[stop] = replay(params[chosen], stop)
        shares = ", ".join(f"{p} {places.count(p) / n:.0%}" for p in PLACES)
        print(
            f"stop_at_border={str(stop).lower():5}  {seconds.mean():.3f} s an episode "
            f"(median {np.median(seconds):.3f}); cube {shares}"
        )
    if args.contacts:
        per_step = contacts(params[chosen])
        touching = (per_step[:, 0] > 0).mean()
        print(
            f"contact points a step, run to the end: arm-cube {per_step[:, 0].mean():.2f} "
            f"(touching in {touching:.0%} of episodes), cube-table {per_step[:, 1].mean():.2f}"
        )
    if args.figure:
        montage(frames[True][:8], frames[False][:8], args.figure)
        print(f"figure: {args.figure}")


if __name__ == "__main__":
    main()
