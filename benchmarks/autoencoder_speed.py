"""The paper's autoencoder: training and inference images/s of plain fp32 (NCHW), fp32 in
channels_last (what taxons uses) and bf16 autocast in channels_last, and the loss each reaches
after the same training, in the same run.

    .venv/bin/python -m benchmarks.autoencoder_speed [--frames 3000] [--epochs 5]

The training is one of TAXONS's at the paper's settings: a buffer of 3000 maze frames (30
generations of 100; here the robot at random free positions), 5 epochs, minibatches of 128.
Every variant starts from the same weights and sees the same minibatch order. The loss is the
mean squared error on 512 held-out frames after the training. Each variant trains twice, with
two minibatch orders; the four fp32 trainings (two layouts, two orders) show how far one
training's loss moves for reasons that have nothing to do with precision. A fast path is
acceptable only where each of its losses is within 5% of the fp32 trainings' mean, or within
the fp32 trainings' own largest distance from it where that is larger (the tolerance stated
in docs/performance.md).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from taxons.core.autoencoder import Autoencoder, resolve_precision
from taxons.envs.maze import ROBOT_RADIUS, HardMaze, distance_to_walls

TOLERANCE = 0.05
ORDERS = (1, 2)  # seeds of the minibatch order; every variant trains with each


def maze_frames(n: int, rng: np.random.Generator) -> np.ndarray:
    points = rng.uniform(0, 600, (4 * n, 2))
    free = points[distance_to_walls(points) > ROBOT_RADIUS][:n]
    return HardMaze().render(free)


def training_flops_per_image(frames: np.ndarray) -> float:
    """Floating-point operations of one training step per image (forward, loss, backward)."""
    from torch.utils.flop_counter import FlopCounterMode

    ae = Autoencoder(seed=0, precision="fp32", device="cpu")
    x = ae._to_input(frames[:16])
    with FlopCounterMode(display=False) as counter:
        (ae.net(x) - x).pow(2).mean().backward()
    return counter.get_total_flops() / len(x)


def matmul_flops_per_second() -> float:
    """fp32 rate of a large matrix product on the same threads: what the CPU can reach."""
    a, b = torch.randn(2048, 2048), torch.randn(2048, 2048)
    a @ b
    start = time.perf_counter()
    for _ in range(10):
        a @ b
    return 10 * 2 * 2048**3 / (time.perf_counter() - start)


def held_out_loss(ae: Autoencoder, frames: np.ndarray) -> float:
    _, errors = ae.describe(frames)
    return float(errors.mean())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=3000)
    parser.add_argument("--epochs", type=int, default=5)
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    frames, test = maze_frames(args.frames, rng), maze_frames(512, rng)
    variants = [
        ("fp32, NCHW", "fp32", torch.contiguous_format),
        ("fp32, channels_last (taxons)", "fp32", torch.channels_last),
        ("bf16 autocast, channels_last", "bf16", torch.channels_last),
    ]
    rows = []
    for label, precision, memory_format in variants:
        for order in ORDERS:
            ae = Autoencoder(seed=0, precision=precision, device="cpu")
            # the precision as asked, even where "bf16" would fall back: this measures it
            ae.precision = precision
            ae.memory_format = memory_format
            ae.net.to(memory_format=memory_format)
            ae.describe(test[:256])  # warm-up: kernels, allocations
            start = time.perf_counter()
            ae.describe(test)
            infer = len(test) / (time.perf_counter() - start)
            start = time.perf_counter()
            ae.train(frames, epochs=args.epochs, rng=np.random.default_rng(order))
            train = args.epochs * len(frames) / (time.perf_counter() - start)
            ae.precision = "fp32"  # every variant's loss measured the same way
            rows.append((label, order, train, infer, held_out_loss(ae, test)))
    fp32 = [r for r in rows if r[0].startswith("fp32")]
    base_train = np.mean([r[2] for r in fp32 if "NCHW" in r[0]])
    base_infer = np.mean([r[3] for r in fp32 if "NCHW" in r[0]])
    base_loss = np.mean([r[4] for r in fp32])
    cpu = torch.device("cpu")
    print(
        f"{len(frames)} frames x {args.epochs} epochs, torch {torch.__version__}, "
        f"{torch.get_num_threads()} threads, CPU capability "
        f"{torch.backends.cpu.get_cpu_capability()}, AVX512-BF16 "
        f"{torch.cpu._is_avx512_bf16_supported()}, AMX {torch.cpu._is_amx_tile_supported()}; "
        f"precision 'auto' runs as {resolve_precision('auto', cpu)} here"
    )
    print(
        f"{'variant':30} {'order':>5} {'train img/s':>16} {'infer img/s':>16} "
        f"{'held-out loss (against the fp32 mean)':>40}"
    )
    for label, order, train, infer, loss in rows:
        print(
            f"{label:30} {order:>5} {train:9.0f} {train / base_train:5.2f}x {infer:9.0f} "
            f"{infer / base_infer:5.2f}x {loss:22.5f} ({loss / base_loss - 1:+6.1%})"
        )
    flops, peak = training_flops_per_image(frames), matmul_flops_per_second()
    ours = np.mean([r[2] for r in fp32 if "channels_last" in r[0]]) * flops
    print(
        f"one training image costs {flops / 1e9:.3f} GFLOP; fp32 channels_last trains at "
        f"{ours / 1e9:.0f} GFLOP/s, {ours / peak:.0%} of a 2048x2048 fp32 matmul's "
        f"{peak / 1e9:.0f} GFLOP/s on the same threads"
    )
    # fp32's own spread: four trainings that differ only in layout and minibatch order
    spread = max(abs(r[4] / base_loss - 1) for r in fp32)
    tolerance = max(TOLERANCE, spread)
    worst = max(abs(r[4] / base_loss - 1) for r in rows if r[0].startswith("bf16"))
    verdict = "within" if worst <= tolerance else "outside"
    print(
        f"tolerance: {tolerance:.1%} (5%, or the fp32 trainings' largest distance from their "
        f"mean, {spread:.1%}); bf16's farthest is {worst:.1%}, {verdict} it"
    )


if __name__ == "__main__":
    main()
