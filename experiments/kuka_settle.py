"""Could a kuka episode stop once the arm holds its last pose and the cube is at rest?

The arm's targets hold the last waypoint over the episode's last 20 % (80 of 400 control
steps), so an episode whose arm has settled there and whose cube has stopped could end early,
if it ended where the full episode ends. This runs each policy's episode in full
(``Kuka.rollout``, timed), then again with a stop: from the first control step of the hold,
the episode ends at the first control step after which every joint turns slower than
``eps`` rad/s and the cube moves slower than ``eps`` (m/s and rad/s). It prints, per ``eps``,
the wall-time ratio of the full episodes to the stopped ones (one process, the same policies)
and how far the stopped episodes' cubes end from the full ones'.

    .venv/bin/python -m experiments.kuka_settle [--policies 100] [--seed 7]
    .venv/bin/python -m experiments.kuka_settle --store store/kuka-1000/kuka/taxons/seed-0

With ``--store``, the policies are the last ``--policies`` of that archive (a search's policies
push the cube far more often than random ones).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import pybullet as p

from taxons.envs.kuka import CUBE_START, MOVE_FRACTION, TABLE_REGION, Kuka, joint_targets

PUSHED = 1e-3  # metres: a cube moved farther than this was pushed


def stopped_episode(env: Kuka, targets: np.ndarray, eps: float) -> tuple[np.ndarray, int]:
    """The cube's final (x, y) and the control steps run, stopping once all is still."""
    c = env._client
    env._reset()
    (lo_x, hi_x), (lo_y, hi_y) = TABLE_REGION
    hold = int(MOVE_FRACTION * env.steps)
    for t in range(env.steps):
        xy = env._control_step(targets[t])
        if not (lo_x <= xy[0] <= hi_x and lo_y <= xy[1] <= hi_y):
            return xy, t + 1
        if t >= hold:
            joints = p.getJointStates(env._arm, env._joints, physicsClientId=c)
            linear, angular = p.getBaseVelocity(env._cube, physicsClientId=c)
            speed = max(max(abs(s[1]) for s in joints), *np.abs(linear), *np.abs(angular))
            if speed < eps:
                return xy, t + 1
    return xy, env.steps


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policies", type=int, default=100)
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument("--store", default=None, help="take the last policies of this archive")
    parser.add_argument("--eps", type=float, action="append", default=None)
    args = parser.parse_args()
    env = Kuka()
    if args.store:
        from taxons.io.store import Store

        with Store.open(args.store) as store:
            params = np.asarray(store.archive()["params"])[-args.policies :]
        source = f"the last {len(params)} policies of {args.store}"
    else:
        params = env.initial_params(np.random.default_rng(args.seed), args.policies)
        source = f"{len(params)} random policies (seed {args.seed})"
    env.rollout(params[:1])  # connect and warm up
    start = time.perf_counter()
    full, _ = env.rollout(params)
    full_time = time.perf_counter() - start
    pushed = np.linalg.norm(full - np.array(CUBE_START[:2]), axis=1) > PUSHED
    print(f"{source}: {pushed.sum()} pushed the cube")
    print(f"full episodes: {full_time / len(params) * 1e3:.1f} ms each")
    targets = joint_targets(params, env.limits, env.steps, env.spread)
    for eps in args.eps or [1e-2, 1e-3]:
        start = time.perf_counter()
        ends, steps = zip(*(stopped_episode(env, t, eps) for t in targets), strict=True)
        stopped_time = time.perf_counter() - start
        error = np.abs(np.array(ends) - full).max(axis=1)
        print(
            f"eps {eps:g}: {np.mean(steps):.1f} of {env.steps} control steps run, "
            f"{full_time / stopped_time:.3f}x; cube's end off the full episode's by at most "
            f"{error.max():.2e} m (99th percentile {np.quantile(error, 0.99):.2e} m)"
        )


if __name__ == "__main__":
    main()
