"""How many random kuka policies touch the cube: genes around the ready pose (taxons's
controller) against genes spread over each joint's whole range.

    .venv/bin/python -m experiments.kuka_reach [--policies 100] [--seed 1]

A policy "moves" the cube when its final (x, y) is more than 1 cm from the start.
"""

from __future__ import annotations

import argparse

import numpy as np

from taxons.envs.kuka import CUBE_START, GENE_LIMIT, READY_POSE, Kuka


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policies", type=int, default=100)
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    env = Kuka()
    genes = env.initial_params(np.random.default_rng(args.seed), args.policies)
    env.rollout(genes[:1])  # connects, so that the joint limits are known
    # the same genes read as fractions of each joint's whole range, then written back as
    # offsets from the ready pose so that the same controller runs them
    whole_range = genes.reshape(-1, 3, 7) / GENE_LIMIT * env.limits
    as_offsets = (whole_range - READY_POSE) / env.spread * GENE_LIMIT
    print(f"{args.policies} random policies, seed {args.seed}")
    for label, params in (
        ("around the ready pose (taxons)", genes),
        ("over each joint's whole range", as_offsets.reshape(len(genes), -1)),
    ):
        final, _ = env.rollout(params)
        moved = np.linalg.norm(final - np.array(CUBE_START[:2]), axis=1) > 0.01
        print(f"{label:34} cube moved by {moved.mean():.0%} of them")


if __name__ == "__main__":
    main()
