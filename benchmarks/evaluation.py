"""Evaluation throughput of each environment: in this process and through the evaluator pool
with 1 and 2 workers, against the bare simulator stepping the same episodes in the same run.

    .venv/bin/python -m benchmarks.evaluation [--env maze ant kuka reacher] [--repeats N]

The raw rate is the simulator alone running the same policies' episodes, with their controls
computed beforehand and nothing else timed: no rendering, no end-of-episode checks, no pool.
The maze: the numba kernel on the same parameters (its controller is part of the kernel); the
ant: MuJoCo's C rollout of the same DMP controls; the kuka: ``restoreState``, then
``setJointMotorControlArray`` with the same targets and ``stepSimulation`` for exactly as
many physics steps as each episode ran; the Reacher: ``mj_step`` on gymnasium's model for a
full episode's physics steps (its policy reads observations, so only the stepping is
replayed). Every evaluator is a ratio to that rate: 0.9 means a tenth of the evaluation's time
is spent outside the simulator (controller, rendering, checks, transfers). Per core, the
2-worker pool's ratio is halved.

For the ant the C rollout (the default) is also compared with stepping from Python.
"""

from __future__ import annotations

import argparse
import os
import time
from collections.abc import Callable

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

from taxons.envs.registry import make_environment
from taxons.run.pool import EvaluatorPool  # noqa: E402

# name -> (environment, options, policies per call)
SETUPS = {
    "maze": ("maze", {"steps": 2000}, 100),
    "ant": ("ant", {"steps": 500}, 40),
    "kuka": ("kuka", {"steps": 400}, 20),
    "reacher": (
        "gym",
        {
            "id": "Reacher-v5",
            "make": {"width": 64, "height": 64},
            "position": "body:fingertip",
            "bounds": [[-0.22, 0.22], [-0.22, 0.22]],
        },
        100,
    ),
}


def rate(evaluate: Callable, params: np.ndarray, repeats: int) -> float:
    evaluate(params)  # warm-up: compilation, worker start, renderer set-up
    start = time.perf_counter()
    for _ in range(repeats):
        evaluate(params)
    return repeats * len(params) / (time.perf_counter() - start)


def raw_evaluations_per_second(name: str, env, params: np.ndarray, repeats: int) -> float:
    """Evaluations/s of the bare simulator stepping the episodes of ``params``."""
    if name == "maze":
        from taxons.envs.maze import BOXES, START, simulate

        starts = np.tile(np.array(START), (len(params), 1))
        nothing = np.zeros((len(params), 0, 2))
        run = lambda: simulate(params, starts, BOXES, env.steps, nothing)  # noqa: E731
    elif name == "ant":
        import mujoco.rollout

        from taxons.envs.ant import dmp_controls

        controls = np.repeat(dmp_controls(params, env.steps), env.frame_skip, axis=1)
        state = np.tile(env.initial_state, (len(params), 1))
        warm = np.zeros((len(params), env.model.nv))

        def run():
            mujoco.rollout.rollout(env.model, env.data, state, controls, initial_warmstart=warm)
    elif name == "kuka":
        run = _kuka_replay(env, params)
    elif name == "reacher":
        import mujoco

        inner = env.env.unwrapped
        m, d = inner.model, inner.data
        steps = env.env.spec.max_episode_steps * inner.frame_skip

        def run():
            for _ in range(len(params)):
                mujoco.mj_resetData(m, d)
                for _ in range(steps):
                    mujoco.mj_step(m, d)
    else:
        raise ValueError(name)
    run()  # warm-up
    start = time.perf_counter()
    for _ in range(repeats):
        run()
    return repeats * len(params) / (time.perf_counter() - start)


def _kuka_replay(env, params: np.ndarray) -> Callable[[], None]:
    """The kuka's episodes as motor targets and physics steps only: each episode's length (it
    ends when the cube leaves the table) is counted in one evaluation beforehand."""
    import pybullet

    from taxons.envs.kuka import joint_targets

    env._connect()
    c, lengths = env._client, []
    step = pybullet.stepSimulation
    for row in params:
        count = [0]

        def counting(*args, count=count, **kwargs):
            count[0] += 1
            return step(*args, **kwargs)

        pybullet.stepSimulation = counting
        try:
            env.rollout(row[None])
        finally:
            pybullet.stepSimulation = step
        lengths.append(count[0] // env.frame_skip)
    targets = joint_targets(params, env.limits, env.steps, env.spread)
    joints = list(range(len(env.limits)))

    def run():
        for b, length in enumerate(lengths):
            pybullet.restoreState(env._start, physicsClientId=c)
            for t in range(length):
                pybullet.setJointMotorControlArray(
                    env._arm,
                    joints,
                    pybullet.POSITION_CONTROL,
                    targetPositions=targets[b, t],
                    forces=env._forces,
                    physicsClientId=c,
                )
                for _ in range(env.frame_skip):
                    step(physicsClientId=c)

    return run


def bench(name: str, repeats: int, ant_python: bool) -> None:
    env_name, options, n = SETUPS[name]
    env = make_environment(env_name, options)
    params = env.initial_params(np.random.default_rng(0), n)
    ceiling = raw_evaluations_per_second(name, env, params, repeats)
    rows = [("raw: the simulator stepping the same episodes", ceiling)]
    rows.append(("in-process, 1 core", rate(env.evaluate, params, repeats)))
    if name == "ant" and ant_python:
        stepped = make_environment("ant", {**options, "rollout": False})
        rows.append(("in-process, Python stepping", rate(stepped.evaluate, params, repeats)))
    for workers in sorted({1, min(2, os.cpu_count() or 1)}):
        with EvaluatorPool(environment=env_name, options=options, workers=workers) as pool:
            rows.append(
                (
                    f"pool, {workers} worker{'s' * (workers > 1)}",
                    rate(pool.evaluate, params, repeats),
                )
            )
    print(f"\n{name}: {n} policies per call, {repeats} repeats after a warm-up")
    print(f"{'evaluator':48} {'evals/s':>10} {'ratio to raw':>13}")
    for label, value in rows:
        print(f"{label:48} {value:10.1f} {value / ceiling:13.2f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", nargs="+", default=list(SETUPS), choices=list(SETUPS))
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--no-ant-python", action="store_true", help="skip the slow comparison")
    args = parser.parse_args()
    for name in args.env:
        bench(name, args.repeats, not args.no_ant_python)


if __name__ == "__main__":
    main()
