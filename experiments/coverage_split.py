"""Coverage split at the grid's outer ring, for stores at one generation: what the ring adds,
how much of the archive lies on it, and how much ends far past the bounds.

    .venv/bin/python -m experiments.coverage_split RUN... [--at GENERATION] [--frames PNG]

A RUN is a store (read live, beside the run writing it) or a run digest (``*.run.npz``, as a
report's ``runs/`` keeps them), so a run whose store is gone can still be split.

Coverage clips every outcome past the bounds into the outer ring of cells, so outcomes far
outside (a kuka cube knocked off the table) count there like outcomes at the edge. The
interior coverage counts only the other cells (over the whole grid's cell count, so the two
parts add up to the coverage). "Far past" is more than a tenth of the bounds' span beyond them.
Prints a markdown table; the coverage column is checked against the store's own history.
``--frames PNG`` draws, for one store, the final frames of policies drawn at random (seeded)
from those of its archive on the ring (the upper sheet) and inside it (the lower), each labelled
with its final (x, y): what the descriptor saw where the two parts differ.

``--bounds X0 X1 Y0 Y1`` counts over other bounds than the run's (the kuka's whole table top,
say, where the run's are the author's cube region, 0.15 m short of the table's far edge): the
same metric over a different region, so the figures differ from the stored coverage and are
not checked against it. A sensitivity check of the metric, not a result to report in its place.

``--region X0 X1 Y0 Y1`` adds two columns on the grid counted (the run's, or ``--bounds``'s):
the share of the cells whose centres lie in [X0, X1) x [Y0, Y1) that the archive fills, and the
share of the archive whose outcomes fall in those cells (clipped as coverage clips them). The
kuka's cells by the arm's base, say, are ``--region 0.1 0.5 -0.45 0.45``.

``--since G`` counts the archive's shares (on the ring, far past, in the region) over the
policies archived in generations G to ``--at`` alone, while the coverage columns stay the whole
archive's: where the search was sending its archive lately, which the cumulative shares blur
(``--since 300 --at 400`` is generation 300-399's hundred rows of 5). NaN where none were.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import h5py
import numpy as np

from taxons.core.coverage import coverage_cells, coverage_grid
from taxons.io.digest import DIGEST_SUFFIX, load_digest
from taxons.tools.repertoire import Repertoire


def on_ring(positions: np.ndarray, bounds: np.ndarray, grid: int) -> np.ndarray:
    """Whether each outcome falls in the grid's outer ring of cells."""
    cells = coverage_cells(positions, bounds, grid)
    return ((cells == 0) | (cells == grid - 1)).any(axis=1)


def share(mask: np.ndarray) -> float:
    """The percentage of ``mask`` that is true; NaN for an empty one (no policy to count)."""
    return 100 * float(mask.mean()) if len(mask) else float("nan")


def split(
    positions: np.ndarray, bounds: np.ndarray, grid: int, counted: np.ndarray | None = None
) -> dict[str, float]:
    """Percentages: coverage, interior coverage, archive share on the ring, far past. The
    shares count the outcomes ``counted`` selects (all by default); coverage counts all."""
    filled = coverage_grid(positions, bounds, grid) > 0
    lo, hi = bounds[:, 0], bounds[:, 1]
    margin = 0.1 * (hi - lo)
    shared = positions if counted is None else positions[counted]
    far = ((shared < lo - margin) | (shared > hi + margin)).any(axis=1)
    return {
        "coverage": 100 * filled.mean(),
        "interior": 100 * filled[1:-1, 1:-1].sum() / filled.size,
        "ring_share": share(on_ring(shared, bounds, grid)),
        "far_share": share(far),
    }


def region_split(
    positions: np.ndarray,
    bounds: np.ndarray,
    grid: int,
    region: np.ndarray,
    counted: np.ndarray | None = None,
) -> dict[str, float]:
    """Percentages over the grid cells whose centres lie in ``region`` ((x0, x1), (y0, y1),
    half-open): of those cells, how many hold an outcome; of the outcomes ``counted`` selects
    (all by default), how many lie in them. NaN where no cell centre lies in the region."""
    lo, hi = bounds[:, 0], bounds[:, 1]
    centres = lo[:, None] + (np.arange(grid) + 0.5) * ((hi - lo) / grid)[:, None]
    inside = (centres >= region[:, :1]) & (centres < region[:, 1:])
    if not inside.any(axis=1).all():
        return {"region_filled": float("nan"), "region_share": float("nan")}
    filled = coverage_grid(positions, bounds, grid) > 0
    cells = coverage_cells(positions if counted is None else positions[counted], bounds, grid)
    return {
        "region_filled": 100 * filled[np.ix_(inside[0], inside[1])].mean(),
        "region_share": share(inside[0][cells[:, 0]] & inside[1][cells[:, 1]]),
    }


def read(run: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A store's or a digest's coverage history, archive generations, positions and bounds."""
    if run.name.endswith(DIGEST_SUFFIX):
        digest = load_digest(run)
        return (
            digest.coverage,
            digest.archive_generation,
            digest.positions.astype(np.float64),
            np.asarray(digest.bounds, dtype=np.float64),
        )
    bounds = np.asarray(Repertoire(run).bounds, dtype=np.float64)
    with h5py.File(run / "archive.h5", "r", locking=False, swmr=True) as f:
        history = f["history/coverage"][:]
        added = f["archive/generation"][:]
        positions = f["archive/positions"][:].astype(np.float64)
    return history, added, positions, bounds


def ring_frames(
    store: Path,
    positions: np.ndarray,
    bounds: np.ndarray,
    grid: int,
    path: Path,
    *,
    count: int,
    seed: int,
) -> None:
    """Writes a contact sheet of ``count`` ring and ``count`` interior final frames of
    ``store``'s archive, whose first rows ``positions`` are (the archive only grows, so the
    archive at a generation is its first rows); fewer where the archive has fewer."""
    from PIL import Image

    from taxons.io.figures import contact_sheet

    with h5py.File(store / "archive.h5", "r", locking=False, swmr=True) as f:
        frames = f["archive/frames"][: len(positions)]
    ring = on_ring(positions, bounds, grid)
    rng = np.random.default_rng(seed)
    sheets = []
    for part in (np.flatnonzero(ring), np.flatnonzero(~ring)):
        if not len(part):
            continue
        take = sorted(rng.choice(part, min(count, len(part)), replace=False))
        labels = [f"({positions[i, 0]:.2f}, {positions[i, 1]:.2f})" for i in take]
        sheets.append(contact_sheet(frames[take], labels=labels, scale=2))
    # the ring's sheet above the inside's, a white band between
    width = max(sheet.shape[1] for sheet in sheets)
    band = np.full((12, width, 3), 255, np.uint8)
    padded = [
        np.pad(x, ((0, 0), (0, width - x.shape[1]), (0, 0)), constant_values=255) for x in sheets
    ]
    stacked = padded[0] if len(padded) == 1 else np.concatenate([padded[0], band, padded[1]])
    Image.fromarray(stacked).save(path)


def box(parser: argparse.ArgumentParser, flag: str, values: list[float] | None):
    """``flag``'s X0 X1 Y0 Y1 as ((x0, x1), (y0, y1)), or None when not given; exits with
    the parser's message when a lower end is not below its upper end."""
    if values is None:
        return None
    out = np.asarray(values, dtype=np.float64).reshape(2, 2)
    if not (out[:, 0] < out[:, 1]).all():
        parser.error(f"{flag} must be X0 < X1 and Y0 < Y1, got {values}")
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("stores", type=Path, nargs="+", help="stores or run digests")
    parser.add_argument("--at", type=int, default=0, help="generation (default: each store's last)")
    parser.add_argument("--grid", type=int, default=50)
    parser.add_argument(
        "--since", type=int, default=0, help="the shares over generations SINCE to --at alone"
    )
    for flag, text in (
        ("--bounds", "count over these bounds instead of the run's (not checked against it)"),
        ("--region", "also the share of the cells in this region filled, and of the archive"),
    ):
        parser.add_argument(flag, type=float, nargs=4, metavar=("X0", "X1", "Y0", "Y1"), help=text)
    parser.add_argument("--frames", type=Path, help="a PNG of one store's ring and inside frames")
    parser.add_argument("--count", type=int, default=12, help="frames of each part (--frames)")
    parser.add_argument("--seed", type=int, default=0, help="the frames' draw (--frames)")
    args = parser.parse_args()
    override, region = (
        box(parser, flag, values)
        for flag, values in (("--bounds", args.bounds), ("--region", args.region))
    )
    if args.since < 0 or (args.at and args.since >= args.at):
        parser.error(f"--since must be at least 0 and below --at, got {args.since}")
    if args.frames and (len(args.stores) != 1 or args.stores[0].name.endswith(DIGEST_SUFFIX)):
        parser.error("--frames draws one store's frames: give one store (a digest has none)")
    columns = ["coverage (%)", "interior (%)", "on the ring (%)", "far past (%)"]
    if region is not None:
        columns += ["region filled (%)", "archive in region (%)"]
    print("| store | generation | " + " | ".join(columns) + " |")
    print("| --- | ---: |" + " ---: |" * len(columns))
    for store in args.stores:
        history, added, positions, bounds = read(store)
        at = args.at or len(history)
        if at > len(history):
            print(f"| {store} | {len(history)} of {at} |" + " |" * len(columns))
            continue
        if args.since >= at:
            raise SystemExit(f"{store}: --since {args.since} is not below its generation {at}")
        kept = positions[added < at]
        counted = added[added < at] >= args.since if args.since else None
        if override is not None:
            bounds = override
        s = split(kept, bounds, args.grid, counted)
        if override is None and abs(s["coverage"] - history[at - 1]) > 1e-6:
            raise SystemExit(f"{store}: {s['coverage']:.2f} % here, {history[at - 1]:.2f} % stored")
        row = (
            f"| {store} | {at} | {s['coverage']:.2f} | {s['interior']:.2f} | "
            f"{s['ring_share']:.1f} | {s['far_share']:.1f} |"
        )
        if region is not None:
            r = region_split(kept, bounds, args.grid, region, counted)
            row += f" {r['region_filled']:.1f} | {r['region_share']:.1f} |"
        print(row)
        if args.frames:
            ring_frames(
                store, kept, bounds, args.grid, args.frames, count=args.count, seed=args.seed
            )
            print(f"\nframes: {args.frames}")


if __name__ == "__main__":
    main()
