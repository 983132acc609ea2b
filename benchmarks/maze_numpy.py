"""The maze's numba simulator against a straightforward NumPy vectorisation of the same robot
(every robot and every wall at once, one step at a time), in the same run.

    .venv/bin/python -m benchmarks.maze_numpy [--robots 100] [--steps 2000]

The two agree to 1e-9 over a short episode (checked); over 2000 steps they part after a while,
since NumPy's and LLVM's sin, cos, exp and tanh differ in the last bits and a robot at a wall is
chaotic, so the timing compares the work, not the trajectories.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from taxons.envs.maze import (
    BOXES,
    LASER_ANGLES,
    LASER_RANGE,
    MAX_WHEEL_SPEED,
    N_HIDDEN,
    N_INPUTS,
    N_OUTPUTS,
    OUTPUT_SCALE,
    ROBOT_RADIUS,
    START,
    HardMaze,
    simulate,
)

CX, CY, UX, UY, HL, HT = (BOXES[:, i] for i in range(6))


def lasers(x: np.ndarray, y: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Distance along each robot's ray to the nearest wall (slab test against every wall)."""
    dx, dy = np.cos(angle)[:, None], np.sin(angle)[:, None]
    px, py = x[:, None] - CX, y[:, None] - CY
    lo = np.zeros((len(x), len(CX)))
    hi = np.full_like(lo, LASER_RANGE)
    ok = np.ones_like(lo, dtype=bool)
    for origin, direction, half in (
        (px * UX + py * UY, dx * UX + dy * UY, HL),
        (-px * UY + py * UX, -dx * UY + dy * UX, HT),
    ):
        flat = np.abs(direction) < 1e-12
        ok &= ~(flat & (np.abs(origin) > half))
        safe = np.where(flat, 1.0, direction)
        a, b = (-half - origin) / safe, (half - origin) / safe
        a, b = np.minimum(a, b), np.maximum(a, b)
        lo = np.where(flat, lo, np.maximum(lo, a))
        hi = np.where(flat, hi, np.minimum(hi, b))
    ok &= lo <= hi
    return np.where(ok, lo, LASER_RANGE).min(axis=1)


def simulate_numpy(params: np.ndarray, steps: int) -> np.ndarray:
    p = params.astype(np.float64)
    n = len(p)
    w1 = p[:, : N_HIDDEN * N_INPUTS].reshape(n, N_HIDDEN, N_INPUTS)
    k = N_HIDDEN * N_INPUTS
    b1 = p[:, k : k + N_HIDDEN]
    k += N_HIDDEN
    w2 = p[:, k : k + N_OUTPUTS * N_HIDDEN].reshape(n, N_OUTPUTS, N_HIDDEN)
    b2 = p[:, k + N_OUTPUTS * N_HIDDEN :]
    x, y, heading = (np.full(n, v) for v in START)
    bump_plus, bump_minus = np.zeros(n), np.zeros(n)
    r2 = ROBOT_RADIUS**2
    for _ in range(steps):
        inputs = np.stack(
            [lasers(x, y, heading + a) / LASER_RANGE for a in LASER_ANGLES]
            + [bump_plus, bump_minus],
            axis=1,
        )
        hidden = 1.0 / (1.0 + np.exp(-(np.einsum("bhi,bi->bh", w1, inputs) + b1)))
        out = np.einsum("boh,bh->bo", w2, hidden) + b2
        wheels = np.clip(OUTPUT_SCALE * np.tanh(out), -MAX_WHEEL_SPEED, MAX_WHEEL_SPEED)
        left, right = wheels[:, 0], wheels[:, 1]
        heading = heading + (right - left) / (2.0 * ROBOT_RADIUS)
        heading = np.arctan2(np.sin(heading), np.cos(heading))
        speed = 0.5 * (left + right)
        nx, ny = x + speed * np.cos(heading), y + speed * np.sin(heading)
        dx, dy = nx[:, None] - CX, ny[:, None] - CY
        t = np.maximum(np.abs(dx * UX + dy * UY) - HL, 0.0)
        o = np.maximum(np.abs(-dx * UY + dy * UX) - HT, 0.0)
        touching = t * t + o * o < r2
        hit = touching.any(axis=1)
        w = touching.argmax(axis=1)  # the first wall touched, as the numba kernel takes
        x, y = np.where(hit, x, nx), np.where(hit, y, ny)
        ddx, ddy = nx - CX[w], ny - CY[w]
        tt = np.clip(ddx * UX[w] + ddy * UY[w], -HL[w], HL[w])
        oo = np.clip(-ddx * UY[w] + ddy * UX[w], -HT[w], HT[w])
        cxp = CX[w] + tt * UX[w] - oo * UY[w]
        cyp = CY[w] + tt * UY[w] + oo * UX[w]
        bearing = np.arctan2(cyp - ny, cxp - nx) - heading
        bearing = np.arctan2(np.sin(bearing), np.cos(bearing))
        bump_plus = (hit & (bearing >= 0.0) & (bearing <= 0.5 * np.pi)).astype(np.float64)
        bump_minus = (hit & (bearing >= -0.5 * np.pi) & (bearing < 0.0)).astype(np.float64)
    return np.stack([x, y, heading], axis=1)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robots", type=int, default=100)
    parser.add_argument("--steps", type=int, default=2000)
    args = parser.parse_args()
    params = HardMaze().initial_params(np.random.default_rng(0), args.robots)
    starts = np.tile(np.array(START), (args.robots, 1))
    no_track = np.zeros((args.robots, 0, 2))
    short = simulate(params, starts, BOXES, 30, no_track)
    np.testing.assert_allclose(simulate_numpy(params, 30), short, rtol=0, atol=1e-9)
    start = time.perf_counter()
    simulate(params, starts, BOXES, args.steps, no_track)
    numba_s = time.perf_counter() - start
    start = time.perf_counter()
    simulate_numpy(params, args.steps)
    numpy_s = time.perf_counter() - start
    rate = args.robots / numba_s
    print(f"{args.robots} robots x {args.steps} steps, one core (both agree over 30 steps)")
    print(f"NumPy vectorised (baseline): {args.robots / numpy_s:8.1f} evals/s  1.00")
    print(f"numba kernel (taxons):       {rate:8.1f} evals/s  {numpy_s / numba_s:.1f}x")


if __name__ == "__main__":
    main()
