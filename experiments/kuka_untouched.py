"""Could a kinematic check skip the kuka episodes in which the arm never touches the cube?

For random policies this runs each episode in full and, in a second client holding only the arm
and a cube at its start, puts the arm at every control step's target pose (no physics) and
takes the nearest the arm comes to the cube (``getClosestPoints``). An episode could be skipped
(its cube left at its start) only if every pushed cube came within some margin of the arm's
target poses, and many untouched ones stayed beyond it. It prints how far the pushed ones
came, how near the untouched ones came, how far an untouched cube still drifts, and the check's
cost against an episode's.

    .venv/bin/python -m experiments.kuka_untouched [--policies 60] [--seed 1]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import pybullet as p
import pybullet_data

from taxons.envs.kuka import ARM_BASE, CUBE_HALF, CUBE_START, N_JOINTS, Kuka, joint_targets
from taxons.util.fds import quiet_output

PUSHED = 1e-3  # metres: a cube moved farther than this was pushed, nearer it only drifted


def nearest_approach(targets: np.ndarray) -> np.ndarray:
    """(B,) the least distance between the arm, posed at each step's targets, and the cube at its
    start; negative where they overlap."""
    with quiet_output():
        c = p.connect(p.DIRECT)
        p.setAdditionalSearchPath(pybullet_data.getDataPath(), physicsClientId=c)
        arm = p.loadURDF("kuka_iiwa/model.urdf", ARM_BASE, useFixedBase=True, physicsClientId=c)
    box = p.createCollisionShape(p.GEOM_BOX, halfExtents=[CUBE_HALF] * 3, physicsClientId=c)
    cube = p.createMultiBody(
        baseMass=0, baseCollisionShapeIndex=box, basePosition=CUBE_START, physicsClientId=c
    )
    nearest = np.full(len(targets), np.inf)
    for b, episode in enumerate(targets):
        for pose in episode:
            for j in range(N_JOINTS):
                p.resetJointState(arm, j, pose[j], physicsClientId=c)
            for point in p.getClosestPoints(arm, cube, 0.5, physicsClientId=c):
                nearest[b] = min(nearest[b], point[8])
    p.disconnect(physicsClientId=c)
    return nearest


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policies", type=int, default=60)
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    env = Kuka()
    params = env.initial_params(np.random.default_rng(args.seed), args.policies)
    env.rollout(params[:1])
    start = time.perf_counter()
    final, _ = env.rollout(params)
    episode = (time.perf_counter() - start) / len(params)
    start = time.perf_counter()
    nearest = nearest_approach(joint_targets(params, env.limits, env.steps, env.spread))
    check = (time.perf_counter() - start) / len(params)
    untouched_end = final[np.argmax(nearest)]
    moved = np.linalg.norm(final - untouched_end, axis=1)
    pushed = moved > PUSHED
    print(f"{len(params)} random policies (seed {args.seed}); {pushed.sum()} pushed the cube")
    ratio = check / episode
    print(f"episode {episode * 1e3:.1f} ms, kinematic check {check * 1e3:.1f} ms ({ratio:.2f}x)")
    print(f"pushed cubes: the arm's target poses came within {nearest[pushed].max():.4f} m at most")
    print(f"untouched cubes: the target poses came as near as {nearest[~pushed].min():.4f} m")
    beyond = (~pushed) & (nearest > nearest[pushed].max())
    print(f"untouched and beyond every pushed one's approach: {beyond.sum()} of {len(params)}")
    drift = moved[~pushed]
    print(f"an untouched cube's end still varies by up to {drift.max():.2e} m between episodes")


if __name__ == "__main__":
    main()
