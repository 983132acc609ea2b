"""What ``autoencoder.divergence_guard`` costs a training, and what it sees on real networks.

    .venv/bin/python -m experiments.divergence_guard [--frames 2500] [--repeats 3] [STORE ...]

Timing: one training of the job's settings (5 epochs, minibatches of 128) on ``--frames`` maze
frames, from the same weights and in the same minibatch order, without the guard and with it
(ratio 1.5), alternated ``--repeats`` times in this process; the figure is the ratio of the
medians. The guard adds two inference passes over the frames (before and after the training),
and the networks the two variants end with must be the same to the bit.

With STOREs: each finished store's final network trains once more on its archive (5 epochs,
order 0) with the guard's two measurements, the archive's eval loss before and after, so that
the ratio a healthy training reaches (and the margin a guard's ratio needs) is read off real
runs. The store is not written.
"""

from __future__ import annotations

import argparse
import copy
import statistics
import time

import numpy as np
import torch

from benchmarks.autoencoder_speed import maze_frames
from taxons.core.autoencoder import Autoencoder

GUARD = 1.5


def timed_trainings(frames: np.ndarray, repeats: int) -> dict[float, list[float]]:
    base = Autoencoder(
        seed=0, device="cpu", code_activation="linear", input_normalisation="per-pixel"
    )
    base.train(frames[:256], epochs=1, rng=np.random.default_rng(0))  # warm-up, and a state
    start = copy.deepcopy(base.state_dict())
    seconds: dict[float, list[float]] = {0.0: [], GUARD: []}
    ends = {}
    for _ in range(repeats):
        for guard in seconds:
            ae = Autoencoder(
                seed=0,
                device="cpu",
                code_activation="linear",
                input_normalisation="per-pixel",
                divergence_guard=guard,
            )
            ae.load_state_dict(copy.deepcopy(start))
            t = time.perf_counter()
            report = ae.train(frames, epochs=5, rng=np.random.default_rng(1))
            seconds[guard].append(time.perf_counter() - t)
            assert not report.undone
            ends[guard] = ae.net.state_dict()
    same = all(torch.equal(ends[0.0][k], ends[GUARD][k]) for k in ends[0.0])
    print(f"the two networks after the training are the same to the bit: {same}")
    return seconds


def retrain(path: str) -> None:
    from taxons.tools.repertoire import Repertoire

    rep = Repertoire(path)
    ae = rep.autoencoder
    if ae is None:
        print(f"{path}: no autoencoder")
        return
    ae.divergence_guard = GUARD
    frames = rep.archive["frames"]
    report = ae.train(frames, epochs=5, rng=np.random.default_rng(0))
    before, after = report.guard_losses
    print(
        f"{path}: {len(frames)} frames, archive loss before {before:.4f}, after {after:.4f}, "
        f"ratio {after / before:.3f}, undone at {GUARD}: {report.undone}"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("stores", nargs="*")
    parser.add_argument("--frames", type=int, default=2500)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    print(f"torch threads: {torch.get_num_threads()}")
    if args.stores:
        for path in args.stores:
            retrain(path)
        return
    frames = maze_frames(args.frames, np.random.default_rng(0))
    seconds = timed_trainings(frames, args.repeats)
    off, on = (statistics.median(seconds[g]) for g in (0.0, GUARD))
    print(
        f"{args.frames} frames, 5 epochs: {off:.2f} s without the guard, {on:.2f} s with it "
        f"(medians of {args.repeats}); ratio {on / off:.3f}"
    )


if __name__ == "__main__":
    main()
