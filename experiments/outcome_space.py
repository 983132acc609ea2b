"""A diagnostic: what the learned outcome space of finished runs carries (issue 13).

    .venv/bin/python -m experiments.outcome_space store/screen-300/*/taxons/seed-0
    .venv/bin/python -m experiments.outcome_space STORE... --figure out.png
    .venv/bin/python -m experiments.outcome_space STORE... --markdown --baselines DIR

For each store: generations done, final coverage, the autoencoder's last training losses
against the loss of predicting the training frames' mean frame (a network below that line
reconstructs the robot; one at it has learned only the background), the final network's mean
reconstruction error on the whole archive, in the space it trains in (its surprise: far above
the last training loss, the last training diverged), and
:func:`taxons.core.outcome_space.summarise` of the archive's codes against its ground-truth
positions (code spread, distance rank correlation, neighbour agreement, and over the coverage
grid's cells: the archive's share in the grid's outer ring, and the share of the code's
variance within cells, over all, in that ring and inside it). With ``--figure``,
one row per store: the archive's positions coloured by the code's first two principal
components, and archived frames above their reconstructions. With ``--markdown``, a table of
each store's job options that differ from the defaults, its seed, generations and coverage,
beside NT's and NS's coverage on the same seed at the same generation (from ``--baselines``, a
campaign directory holding ``*/nt/seed-N`` and ``*/ns/seed-N`` stores).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from taxons.core.coverage import coverage_cells
from taxons.core.outcome_space import summarise
from taxons.io.store import Store
from taxons.tools.repertoire import Repertoire


def mean_frame_loss(frames: np.ndarray) -> float:
    x = frames.astype(np.float64) / 255.0
    return float(((x - x.mean(axis=0)) ** 2).mean())


def describe(path: Path, repertoire: Repertoire) -> dict:
    with Store.open(path) as store:
        history = store.history()
        buffer = store.file["buffer/frames"][()]
    archive = repertoire.archive
    losses = history["ae_loss"][~np.isnan(history["ae_loss"])]
    row = {
        "store": str(path),
        "generations": len(history["coverage"]),
        "coverage": float(history["coverage"][-1]),
        "last_losses": losses[-3:].round(4).tolist(),
        "mean_frame_loss": mean_frame_loss(buffer.reshape(-1, *buffer.shape[-3:])),
    }
    if repertoire.method.uses_autoencoder:
        row["archive_loss"] = float(repertoire.autoencoder.describe(archive["frames"])[1].mean())
        # the run's own coverage grid, so that the cells are those its coverage counted
        grid = repertoire.job.coverage.grid
        cells = None
        if np.isfinite(repertoire.bounds).all():
            cells = coverage_cells(archive["positions"], repertoire.bounds, grid)
        row.update(summarise(archive["latents"], archive["positions"], cells=cells, grid=grid))
    return row


def _options(job) -> str:
    """The job's autoencoder and environment options that differ from the defaults."""
    from dataclasses import asdict

    from taxons.core.job import AutoencoderConfig

    changed = [
        f"{k} = {v!r}"
        for k, v in asdict(job.autoencoder).items()
        if v != getattr(AutoencoderConfig(), k)
    ]
    env = {k: v for k, v in job.environment.options.items() if k != "steps"}
    return ", ".join(changed + [f"{k} = {v!r}" for k, v in env.items()]) or "(defaults)"


def _baseline(baselines: Path | None, method: str, seed: int, generations: int) -> str:
    if baselines is None:
        return ""
    for store in baselines.glob(f"*/{method}/seed-{seed}"):
        with Store.open(store) as s:
            coverage = s.history()["coverage"]
        if len(coverage) >= generations:
            return f"{coverage[generations - 1]:.2f}"
    return ""


def markdown(runs: dict[Path, Repertoire], baselines: Path | None) -> str:
    lines = [
        "| job | options (beyond the defaults) | seed | generations | coverage | NT | NS |"
        " loss vs mean frame |",
        "| --- | --- | ---: | ---: | ---: | ---: | ---: | --- |",
    ]
    for path, rep in runs.items():
        r = describe(path, rep)
        g = r["generations"]
        losses = r["last_losses"]
        learned = ""
        if losses:
            ratio = losses[-1] / r["mean_frame_loss"]
            learned = (
                "below (robot learned)"
                if ratio < 0.9
                else "at the floor"
                if ratio < 1.1
                else "above (maze not learned yet)"
            )
        lines.append(
            f"| {rep.job.name} | {_options(rep.job)} | {rep.job.seed} | {g} | "
            f"{r['coverage']:.2f} | "
            f"{_baseline(baselines, 'nt', rep.job.seed, g)} | "
            f"{_baseline(baselines, 'ns', rep.job.seed, g)} | {learned} |"
        )
    return "\n".join(lines)


def figure(runs: dict[Path, Repertoire], out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from taxons.envs.extras import ground_truth_axes, start_position

    # the frames' strip is six frames wide: a wider column for it, so it fills its panel
    fig, axes = plt.subplots(
        len(runs),
        3,
        figsize=(15, 4.2 * len(runs)),
        squeeze=False,
        gridspec_kw={"width_ratios": [1, 1, 1.5]},
    )
    for row, (path, rep) in zip(axes, runs.items(), strict=True):
        codes, positions, frames = (rep.archive[k] for k in ("latents", "positions", "frames"))
        centred = codes - codes.mean(axis=0)
        components = centred @ np.linalg.svd(centred, full_matrices=False)[2][:2].T
        (x0, x1), (y0, y1) = rep.bounds
        name = rep.job.environment.name
        units, y_down = ground_truth_axes(name)
        start = start_position(name)
        short = "/".join(Path(path).parts[-3:])
        for k in range(2):
            dots = row[k].scatter(
                positions[:, 0], positions[:, 1], c=components[:, k], s=4, cmap="viridis"
            )
            if start is not None:
                row[k].plot(*start, marker="X", color="red", markersize=8, label="start")
                row[k].legend(fontsize=7, loc="upper right")
            row[k].set(xlim=(x0, x1), ylim=(y1, y0) if y_down else (y0, y1), aspect="equal")
            row[k].set_xlabel(f"x ({units})", fontsize=8)
            row[k].set_ylabel(f"y ({units}{', down' if y_down else ''})", fontsize=8)
            row[k].set_title(f"{short}\nfinal positions coloured by code PC{k + 1}", fontsize=9)
            fig.colorbar(dots, ax=row[k], fraction=0.046, pad=0.02, label=f"PC{k + 1}")
        picks = np.linspace(0, len(frames) - 1, 6).astype(int)
        shown = np.concatenate(
            [
                np.concatenate(list(frames[picks]), 1),
                np.concatenate(list(rep.autoencoder.reconstruct(frames[picks])), 1),
            ]
        )
        row[2].imshow(shown)
        labels = ", ".join(str(int(i)) for i in picks)
        row[2].set_title(f"archived frames {labels} (top), reconstructions (bottom)", fontsize=8)
        row[2].axis("off")
    fig.tight_layout()
    fig.savefig(out, dpi=100)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("stores", nargs="+", type=Path)
    parser.add_argument("--figure", type=Path)
    parser.add_argument("--markdown", action="store_true")
    parser.add_argument("--baselines", type=Path)
    args = parser.parse_args()
    runs = {path: Repertoire(path) for path in args.stores}
    if args.markdown:
        print(markdown(runs, args.baselines))
        return
    print(
        f"{'store':<44} {'gens':>5} {'cov %':>6} {'last losses':>24} {'mean-frame':>10} "
        f"{'archive':>8} {'spread min/med/max':>20} {'live':>5} {'rank corr':>9} {'nbr agree':>9} "
        f"{'edge %':>6} {'in-cell all/edge/inside':>23}"
    )
    for path, rep in runs.items():
        r = describe(path, rep)
        spread = "/".join(f"{r.get(f'spread_{s}', np.nan):.3f}" for s in ("min", "median", "max"))
        live = r.get("live_dimensions", "")
        within = "/".join(
            f"{r.get(f'within_cell_share{s}', np.nan):.3f}" for s in ("", "_edge", "_inside")
        )
        print(
            f"{r['store']:<44} {r['generations']:>5} {r['coverage']:>6.2f} "
            f"{str(r['last_losses']):>24} {r['mean_frame_loss']:>10.4f} "
            f"{r.get('archive_loss', np.nan):>8.4f} {spread:>20} {live:>5} "
            f"{r.get('rank_correlation', np.nan):>9.3f} "
            f"{r.get('neighbour_agreement', np.nan):>9.3f} "
            f"{100 * r.get('edge_share', np.nan):>6.1f} {within:>23}"
        )
    if args.figure:
        figure({p: r for p, r in runs.items() if r.method.uses_autoencoder}, args.figure)


if __name__ == "__main__":
    main()
