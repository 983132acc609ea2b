"""A diagnostic: how well the paper's autoencoder encodes the maze robot's position.

    .venv/bin/python -m experiments.autoencoder_probe --radius 20 40 --trainings 3

Renders 3600 frames of the robot at uniformly random free positions, trains the autoencoder on
3000 of them as the search would (5 epochs per training), and after each training reports, on
the 600 others: the reconstruction loss, the R² of a linear fit of (x, y) from the latent
code, and the rank correlation between latent and ground-truth distances of random pairs
(what novelty search relies on).
"""

from __future__ import annotations

import argparse

import numpy as np
from scipy.stats import spearmanr

from taxons.core.autoencoder import Autoencoder
from taxons.envs.maze import ROBOT_RADIUS, HardMaze, distance_to_walls


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--radius", type=float, nargs="+", default=[20.0, 40.0])
    parser.add_argument("--trainings", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    rng = np.random.default_rng(args.seed)
    points = np.zeros((0, 2))
    while len(points) < 3600:
        p = rng.uniform(10, 590, (1000, 2))
        points = np.concatenate([points, p[distance_to_walls(p) > ROBOT_RADIUS]])
    train, test = points[:3000], points[3000:3600]
    print(f"{'radius':>6} {'training':>8} {'loss':>8} {'R2 x':>6} {'R2 y':>6} {'rank corr':>9}")
    for radius in args.radius:
        env = HardMaze(draw_radius=radius)
        train_frames, test_frames = env.render(train), env.render(test)
        ae = Autoencoder(seed=args.seed)
        order = np.random.default_rng(args.seed)
        for t in range(args.trainings):
            report = ae.train(train_frames, epochs=5, rng=order)
            z = ae.encode(test_frames).astype(np.float64)
            x = np.c_[z, np.ones(len(z))]
            fit = x @ np.linalg.lstsq(x, test, rcond=None)[0]
            r2 = 1 - ((test - fit) ** 2).sum(0) / ((test - test.mean(0)) ** 2).sum(0)
            i, j = order.integers(0, len(test), (2, 3000))
            rho = spearmanr(
                np.linalg.norm(z[i] - z[j], axis=1), np.linalg.norm(test[i] - test[j], axis=1)
            )[0]
            print(
                f"{radius:6.0f} {t + 1:8d} {report.epoch_losses[-1]:8.5f} {r2[0]:6.3f} "
                f"{r2[1]:6.3f} {rho:9.3f}",
                flush=True,
            )


if __name__ == "__main__":
    main()
