"""Evaluation throughput of each environment: in this process and through the evaluator pool
with 1 and 2 workers, beside the simulator's raw stepping rate measured in the same run.

    .venv/bin/python -m benchmarks.evaluation [--env maze ant kuka reacher] [--repeats N]

The raw rate is the bare simulator stepping the same scene with nothing else: no controller,
no rendering, no pool (the maze: its numba kernel with constant wheel speeds; the ant: MuJoCo's
C rollout with zero controls; the kuka: ``stepSimulation`` with the arm holding still; the
reacher: ``mj_step`` on gymnasium's model). It is turned into the evaluations/s it would allow,
physics steps/s divided by the physics steps of a full episode, and every evaluator is given as
a ratio to it, so a ratio of 0.5 means half of the evaluation's time is spent outside the
simulator's stepping (controller, rendering, transfers). Episodes that end early (an ant at the
arena's border, a cube off the table) make ratios above 1 possible.

For the ant the C rollout (the default) is also compared with stepping from Python.
"""

from __future__ import annotations

import argparse
import os
import time
from collections.abc import Callable

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

from taxons.environment import make_environment  # noqa: E402
from taxons.pool import EvaluatorPool  # noqa: E402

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


def raw_steps_per_second(name: str, env, seconds: float = 2.0) -> tuple[float, int]:
    """(physics steps/s of the bare simulator, physics steps of a full episode)."""
    if name == "maze":
        from taxons.maze import BOXES, START, simulate

        n, steps = 100, env.steps
        params = np.zeros((n, env.spec.param_count), np.float32)
        params[:, -2:] = 1.0  # output biases: both wheels forward, no input dependence
        starts = np.tile(np.array(START), (n, 1))
        simulate(params, starts, BOXES, 10, np.zeros((n, 0, 2)))  # compile
        t = time.perf_counter()
        simulate(params, starts, BOXES, steps, np.zeros((n, 0, 2)))
        return n * steps / (time.perf_counter() - t), steps
    if name == "ant":
        import mujoco.rollout

        n, steps = 20, env.steps * env.frame_skip
        control = np.zeros((n, steps, env.model.nu))
        state = np.tile(env.initial_state, (n, 1))
        mujoco.rollout.rollout(env.model, env.data, state, control[:, :10])
        t = time.perf_counter()
        mujoco.rollout.rollout(env.model, env.data, state, control)
        return n * steps / (time.perf_counter() - t), steps
    if name == "kuka":
        import pybullet

        env._connect()
        c = env._client
        pybullet.restoreState(env._start, physicsClientId=c)
        # the motors keep their last targets across restoreState: hold the arm upright
        pybullet.setJointMotorControlArray(
            env._arm,
            list(range(7)),
            pybullet.POSITION_CONTROL,
            targetPositions=[0.0] * 7,
            forces=env._forces,
            physicsClientId=c,
        )
        count, t = 0, time.perf_counter()
        while time.perf_counter() - t < seconds:
            for _ in range(1000):
                pybullet.stepSimulation(physicsClientId=c)
            count += 1000
        return count / (time.perf_counter() - t), env.steps * env.frame_skip
    if name == "reacher":
        import mujoco

        inner = env.env.unwrapped
        m, d = inner.model, inner.data
        count, t = 0, time.perf_counter()
        while time.perf_counter() - t < seconds:
            for _ in range(1000):
                mujoco.mj_step(m, d)
            count += 1000
        # gymnasium steps the model frame_skip times per environment step
        return count / (time.perf_counter() - t), env.env.spec.max_episode_steps * inner.frame_skip
    raise ValueError(name)


def bench(name: str, repeats: int, ant_python: bool) -> None:
    env_name, options, n = SETUPS[name]
    env = make_environment(env_name, options)
    params = env.initial_params(np.random.default_rng(0), n)
    raw, episode = raw_steps_per_second(name, env)
    ceiling = raw / episode
    rows = [(f"raw stepping, 1 core ({raw:,.0f} steps/s)", ceiling)]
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
    print(
        f"\n{name}: {n} policies per call, {episode} physics steps per full episode, "
        f"{repeats} repeats"
    )
    print(f"{'evaluator':42} {'evals/s':>10} {'ratio to raw':>13}")
    for label, value in rows:
        print(f"{label:42} {value:10.1f} {value / ceiling:13.2f}")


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
