"""The paper's autoencoder: training and inference images/s in fp32 and with bf16 autocast,
and the loss each reaches after the same training, in the same run.

    .venv/bin/python -m benchmarks.autoencoder_speed [--frames 1536] [--epochs 3]

Frames are maze frames of the robot at random free positions. Both precisions start from the
same weights and see the same minibatch order. Inputs are channels_last in both (the
autoencoder always uses that layout).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from taxons.autoencoder import Autoencoder, resolve_precision
from taxons.maze import ROBOT_RADIUS, HardMaze, distance_to_walls


def maze_frames(n: int, rng: np.random.Generator) -> np.ndarray:
    points = rng.uniform(0, 600, (4 * n, 2))
    free = points[distance_to_walls(points) > ROBOT_RADIUS][:n]
    return HardMaze().render(free)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=1536)
    parser.add_argument("--epochs", type=int, default=3)
    args = parser.parse_args()
    frames = maze_frames(args.frames, np.random.default_rng(0))
    rows = []
    for precision in ("fp32", "bf16"):
        ae = Autoencoder(seed=0, precision=precision, device="cpu")
        ae.describe(frames[:256])  # warm-up: kernels, allocations
        start = time.perf_counter()
        ae.describe(frames)
        infer = len(frames) / (time.perf_counter() - start)
        start = time.perf_counter()
        report = ae.train(frames, epochs=args.epochs, rng=np.random.default_rng(1))
        train = args.epochs * len(frames) / (time.perf_counter() - start)
        rows.append((precision, ae.precision, train, infer, report.epoch_losses[-1]))
    base_train, base_infer, base_loss = rows[0][2], rows[0][3], rows[0][4]
    print(
        f"{len(frames)} frames, {args.epochs} epochs, torch {torch.__version__}, "
        f"{torch.get_num_threads()} threads; 'auto' resolves to "
        f"{resolve_precision('auto', torch.device('cpu'))} here"
    )
    print(
        f"{'precision':10} {'runs as':8} {'train img/s':>12} {'infer img/s':>12} {'last loss':>10}"
    )
    for asked, ran, train, infer, loss in rows:
        print(
            f"{asked:10} {ran:8} {train:8.0f} {train / base_train:4.2f}x "
            f"{infer:8.0f} {infer / base_infer:4.2f}x {loss:10.5f} ({loss / base_loss - 1:+.1%})"
        )


if __name__ == "__main__":
    main()
