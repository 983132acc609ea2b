"""Where a generation's time goes, and how it grows with the archive, from a store's history.

    .venv/bin/python -m benchmarks.generation_split store/maze

Prints, for each part of a generation, the total seconds and its share of the run's wall time,
and its median over the generations without an autoencoder training. The autoencoder's time is
split into describing the population (every generation) and training with the re-encoding of
the archive (the generations that train; their describing is taken as the median of the
others'). The overhead is everything that is neither simulation nor autoencoder: novelty and
selection, mutation, store writes, checkpoints, the rerun recording and progress output
("other": the wall time no part accounts for). The pool's inter-process transfers are inside
"evaluation"; ``benchmarks.evaluation`` measures them (pool against in-process).

Then the growth table: the median of each part over the generations without training, in
blocks of a tenth of the run, against the archive's size; and the trainings' growth, a least-
squares line of each training's seconds against the archive's size when it trained. A training
set that holds the archive ("archive", "buffer+archive") trains on more frames as the archive
grows; every set re-encodes the whole archive after it, so even the buffer's trainings grow a
little.
"""

from __future__ import annotations

import sys

import numpy as np

from taxons.io.store import Store


def main() -> None:
    with Store.open(sys.argv[1]) as store:
        h = store.history()
        job = store.job
    wall = np.diff(np.concatenate([[0.0], h["wall_time"]]))
    trained = ~np.isnan(h["ae_loss"])
    plain = ~trained
    describe = np.where(trained, np.median(h["time_autoencoder"][plain]), h["time_autoencoder"])
    parts = {
        "evaluation": h["time_evaluate"],
        "describe": describe,
        "training": h["time_autoencoder"] - describe,
        "novelty+select": h["time_novelty"],
        "store": h["time_store"],
        "checkpoint": h["time_checkpoint"],
    }
    parts["other"] = wall - sum(parts.values())
    overhead = ("novelty+select", "store", "checkpoint", "other")
    total = wall.sum()
    print(
        f"{len(wall)} generations, {trained.sum()} trainings, wall {h['wall_time'][-1]:.1f} s "
        f"({h['wall_time'][-1] / 60:.1f} min), final archive {int(h['archive_size'][-1])}"
    )
    print(
        f"{'part':16} {'whole run (s)':>13} {'share':>7} {'median ms, gens without training':>34}"
    )
    for name, part in parts.items():
        print(
            f"{name:16} {part.sum():13.1f} {part.sum() / total:7.1%} "
            f"{1000 * np.median(part[plain]):34.2f}"
        )
    print(f"{'generation':16} {total:13.1f} {1:7.1%} {1000 * np.median(wall[plain]):34.2f}")
    over = sum(parts[n] for n in overhead)
    share = np.median(over[plain]) / np.median(wall[plain])
    print(
        f"overhead (novelty, selection, store, checkpoint, recording, rest): {over.sum():.1f} s, "
        f"{over.sum() / total:.2%} of the run, {share:.2%} of a median generation without training"
    )
    print("\ngrowth: medians (ms) over the generations without training, per tenth of the run")
    header = f"{'generations':>13} {'archive':>8}" + "".join(f" {n[:10]:>10}" for n in parts)
    print(header + f" {'generation':>10}")
    blocks = np.array_split(np.arange(len(wall)), 10)
    for idx in blocks:
        sel = idx[plain[idx]]
        if not len(sel):
            continue
        cells = "".join(f" {1000 * np.median(p[sel]):10.2f}" for p in parts.values())
        print(
            f"{idx[0]:>6}-{idx[-1]:<6} {int(h['archive_size'][idx[-1]]):>8}{cells}"
            f" {1000 * np.median(wall[sel]):10.2f}"
        )
    seconds = parts["training"][trained]
    if len(seconds):
        print(
            f"trainings: {len(seconds)}, first {seconds[0]:.1f} s, "
            f"median {np.median(seconds):.1f} s, last {seconds[-1]:.1f} s "
            "(with the re-encoding of the archive)"
        )
    if len(seconds) > 1:
        archive = h["archive_size"][trained].astype(float)
        slope, intercept = np.polyfit(archive, seconds, 1)
        fit = intercept + slope * archive
        r2 = 1 - ((seconds - fit) ** 2).sum() / max(((seconds - seconds.mean()) ** 2).sum(), 1e-12)
        a = job.autoencoder
        print(
            f"trainings against the archive ({a.training_set!r} set"
            + (f", {a.training_frames} frames drawn" if a.training_frames else "")
            + f", {a.epochs} epochs): {intercept:.1f} s {'-' if slope < 0 else '+'} "
            f"{1000 * abs(slope):.2f} ms per archived "
            f"policy (least squares, R^2 {r2:.2f}; archive {int(archive[0])} to {int(archive[-1])})"
        )


if __name__ == "__main__":
    main()
