"""Where a kuka evaluation's time goes: the episode's physics and control loop, the final
frame, the rebuilt start that makes episodes independent (against a whole ``resetSimulation``
and reload), and the bare scene stepping with the arm still and with the arm moving.

    .venv/bin/python -m benchmarks.kuka_split [--policies 20] [--profile]

With ``--profile`` it also splits the episodes' physics by pybullet's own profile timings
(``STATE_LOGGING_PROFILE_TIMINGS``: the solver's iterations and set-up, collision detection,
the multibody integration), as shares of the time inside ``stepSimulation``; shares, unlike
times, hold on a loaded machine.
"""

from __future__ import annotations

import argparse
import collections
import json
import re
import tempfile
import time
from pathlib import Path

import numpy as np
import pybullet
import pybullet_data

from taxons.envs.kuka import ARM_BASE, READY_POSE, TABLE_BASE, Kuka
from taxons.util.fds import quiet_output


def reload_seconds(repeats: int = 10) -> float:
    """A whole ``resetSimulation`` and reload of the arm and the table, in a client of its
    own: the alternative to the rebuilt start."""
    with quiet_output():
        c = pybullet.connect(pybullet.DIRECT)
        pybullet.setAdditionalSearchPath(pybullet_data.getDataPath(), physicsClientId=c)
        start = time.perf_counter()
        for _ in range(repeats):
            pybullet.resetSimulation(physicsClientId=c)
            pybullet.loadURDF(
                "kuka_iiwa/model.urdf", ARM_BASE, useFixedBase=True, physicsClientId=c
            )
            pybullet.loadURDF("table/table.urdf", TABLE_BASE, useFixedBase=True, physicsClientId=c)
        seconds = (time.perf_counter() - start) / repeats
        pybullet.disconnect(physicsClientId=c)
    return seconds


def steps_per_second(env: Kuka, targets, steps: int = 2000) -> float:
    c = env._client
    env._reset()
    if targets is not None:
        pybullet.setJointMotorControlArray(
            env._arm,
            list(range(7)),
            pybullet.POSITION_CONTROL,
            targetPositions=targets,
            forces=env._forces,
            physicsClientId=c,
        )
    start = time.perf_counter()
    for _ in range(steps):
        pybullet.stepSimulation(physicsClientId=c)
    return steps / (time.perf_counter() - start)


#: pybullet's profile sections, by what they do (each is inclusive of the ones it calls)
SECTIONS = {
    "solver iterations": "solveGroupCacheFriendlyIterations",
    "solver set-up (contacts, friction, motors)": "solveGroupCacheFriendlySetup",
    "collision detection": "performDiscreteCollisionDetection",
    "multibody integration (velocities, positions)": (
        "btMultiBody stepVelocities",
        "btMultiBody stepPositions",
    ),
}


def profile_shares(env: Kuka, params: np.ndarray) -> tuple[dict[str, float], float]:
    """Each section's share of the time inside ``stepSimulation`` over these episodes, and the
    solver's mean iterations a call (it leaves its 150 early once the residual is small)."""
    c = env._client
    totals: collections.Counter[str] = collections.Counter()
    calls: collections.Counter[str] = collections.Counter()
    with tempfile.TemporaryDirectory() as tmp:
        log = pybullet.startStateLogging(
            pybullet.STATE_LOGGING_PROFILE_TIMINGS, str(Path(tmp) / "timings"), physicsClientId=c
        )
        with quiet_output():
            env.rollout(params)
            pybullet.stopStateLogging(log, physicsClientId=c)
        for path in Path(tmp).iterdir():
            opened: dict[str, float] = {}
            for event in json.loads(path.read_text())["traceEvents"]:
                # each event's name carries a running number: pair its begin with its end
                name = event["name"]
                if event["ph"] == "B":
                    opened[name] = event["ts"]
                elif name in opened:
                    base = re.sub(r"\d+$", "", name)
                    totals[base] += event["ts"] - opened.pop(name)
                    calls[base] += 1
    whole = totals["internalSingleStepSimulation"]
    shares = {}
    for label, names in SECTIONS.items():
        names = (names,) if isinstance(names, str) else names
        shares[label] = sum(totals[n] for n in names) / whole
    shares["other"] = 1.0 - sum(shares.values())
    return shares, calls["solveSingleIteration"] / max(calls["solveGroup"], 1)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policies", type=int, default=20)
    parser.add_argument("--profile", action="store_true", help="split the physics by section")
    args = parser.parse_args()
    env = Kuka()
    params = env.initial_params(np.random.default_rng(0), args.policies)
    env.rollout(params[:1])
    start = time.perf_counter()
    env.rollout(params)
    episode = (time.perf_counter() - start) / len(params)
    start = time.perf_counter()
    for _ in range(50):
        env._frame()
    frame = (time.perf_counter() - start) / 50
    start = time.perf_counter()
    for _ in range(50):
        env._reset()
    reset = (time.perf_counter() - start) / 50
    reload = reload_seconds()
    still = steps_per_second(env, np.zeros(7))
    moving = steps_per_second(env, READY_POSE)
    physics = env.steps * env.frame_skip
    print(f"episode (physics + control loop): {episode * 1e3:.1f} ms for {physics} steps")
    print(f"final frame (TinyRenderer 64x64): {frame * 1e3:.1f} ms")
    print(
        f"rebuilt start (new cube, arm reset, settle; part of the episode): {reset * 1e3:.1f} ms"
        f" = {reset / episode:.1%} of an episode; a whole reload instead: {reload * 1e3:.1f} ms"
        f" = {reload / episode:.1%}"
    )
    print(f"bare scene, arm still:  {still:,.0f} steps/s ({physics / still * 1e3:.1f} ms/episode)")
    print(
        f"arm moving to the ready pose: {moving:,.0f} steps/s "
        f"({physics / moving * 1e3:.1f} ms/episode)"
    )
    if args.profile:
        # pybullet's logger keeps a bounded number of timings: a few episodes fill it
        print("the physics of 4 episodes, by pybullet's profile timings:")
        shares, iterations = profile_shares(env, params[:4])
        for label, share in shares.items():
            print(f"  {label:48s} {share:6.1%}")
        print(f"  solver iterations a call (of 150): {iterations:.1f}")


if __name__ == "__main__":
    main()
