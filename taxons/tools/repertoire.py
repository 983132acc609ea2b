"""Using a repertoire: export it, replay a policy, reach a goal (the paper's Section VI).

:class:`Repertoire` opens a store with what these need: the job, a fresh copy of its
environment, the archive and, for the methods that have one, the autoencoder of the last
checkpoint, whose codes are the archived latents.

Goal reaching: the goal observation (an image, or one the environment renders for a target
position) is encoded by the run's autoencoder, and the archived policy whose outcome descriptor
is nearest (Euclidean) is picked and replayed. Replays are exact
(``tests/tools/replay_test.py``), so the evaluation over a grid of goals reads the reached
positions from the archive instead of re-running every pick.
"""

from __future__ import annotations

import csv
import re
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from taxons.core.coverage import coverage
from taxons.core.job import Job
from taxons.core.methods import METHODS, METRIC_NAMES
from taxons.envs.environment import FRAME_SHAPE
from taxons.envs.extras import extra, reachable
from taxons.envs.registry import make_environment
from taxons.io.checkpoint import CHECKPOINT_DIR, load_autoencoder, load_checkpoint
from taxons.io.figures import contact_sheet, save_png
from taxons.io.store import Store

__all__ = [
    "EXPORT_OUTPUTS",
    "ReachResult",
    "ReplayResult",
    "Repertoire",
    "clear_export",
    "load_goal_image",
]


@dataclass(frozen=True)
class ReachResult:
    """A goal reached: the policy picked, the goal's position (where one was given), where
    the policy ended, its final frame and how far its code lies from the goal's."""

    index: int
    goal: np.ndarray | None
    reached: np.ndarray
    frame: np.ndarray
    distance_in_code: float

    def miss(self) -> float | None:
        """The distance from the goal to where the policy ended, when the goal had one."""
        if self.goal is None:
            return None
        return float(np.linalg.norm(self.reached - self.goal))


@dataclass(frozen=True)
class ReplayResult:
    """An archived policy run again: its final position and whether the frame and position
    are the stored ones to the bit."""

    index: int
    position: np.ndarray
    same: bool


def load_goal_image(path: Path, notes: list[str] | None = None) -> np.ndarray:
    """An image file as a 64x64 RGB uint8 frame: converted to RGB and resized with a box
    filter if need be; each conversion made is appended to ``notes``, for the user to see."""
    from PIL import Image

    notes = notes if notes is not None else []
    with Image.open(path) as image:
        if image.mode != "RGB":
            notes.append(f"{path}: a {image.mode} image, converted to RGB")
            image = image.convert("RGB")
        if image.size != (FRAME_SHAPE[1], FRAME_SHAPE[0]):
            w, h = image.size
            notes.append(
                f"{path}: {w}x{h} pixels, resized to the frames' {FRAME_SHAPE[1]}x{FRAME_SHAPE[0]}"
                + (" (another aspect ratio: the picture is stretched)" if w != h else "")
            )
            image = image.resize((FRAME_SHAPE[1], FRAME_SHAPE[0]), Image.Resampling.BOX)
        return np.array(image, dtype=np.uint8)  # a writable copy: torch reads it


class Repertoire:
    """A finished (or checkpointed) run, read for use.

    Raises:
        StoreError: the store cannot be opened.
    """

    def __init__(self, path: str | Path):
        self.path = Path(path)
        with Store.open(self.path) as store:
            self.archive = store.archive()
            self.job: Job = store.job
            self.bounds = store.bounds
        self.method = METHODS[self.job.method]
        self._environment = None
        self._autoencoder = None

    def __len__(self) -> int:
        return len(self.archive["params"])

    @property
    def environment(self):
        if self._environment is None:
            # read from the store: its module:Class is imported only where the user allowed it
            self._environment = make_environment(
                self.job.environment.name, self.job.environment.options, stored=True
            )
        return self._environment

    @property
    def autoencoder(self):
        """The autoencoder of the last checkpoint (None for methods without one)."""
        if self._autoencoder is None and self.method.uses_autoencoder:
            from taxons.core.search import make_autoencoder

            directory = self.path / CHECKPOINT_DIR
            checkpoint = load_checkpoint(directory)
            self._autoencoder = make_autoencoder(self.job)
            self._autoencoder.load_state_dict(
                load_autoencoder(
                    directory, checkpoint.autoencoder_file, checkpoint.autoencoder_sha256
                )
            )
        return self._autoencoder

    def check_index(self, index: int) -> None:
        if not 0 <= index < len(self):
            valid = f"valid indices: 0-{len(self) - 1}" if len(self) else "the archive is empty"
            raise IndexError(f"{self.path}: no archived policy {index} ({valid})")

    def replay(self, index: int) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """Re-runs archived policy ``index``: its final (x, y), frame and, where the
        environment records one, its trajectory (T, 2)."""
        self.check_index(index)
        params = self.archive["params"][index : index + 1]
        env = self.environment
        outcome = env.evaluate(params)
        trajectory = None
        rollout = extra(env, "rollout")
        if rollout is not None:
            _, track = rollout(params, record=True)
            trajectory = np.asarray(track[0], dtype=np.float64)
        return outcome.positions[0], outcome.frames[0], trajectory

    def replay_to(self, index: int, path: Path) -> ReplayResult:
        """Re-runs archived policy ``index`` and writes its trajectory and final frame, beside
        the stored one, to the rerun recording ``path``.

        Raises:
            IndexError: no such policy. OSError: the recording cannot be written.
        """
        from taxons.io.recording import write_replay

        position, frame, trajectory = self.replay(index)
        stored = self.archive["frames"][index]
        same = np.array_equal(frame, stored) and np.array_equal(
            position, self.archive["positions"][index], equal_nan=True
        )
        path.parent.mkdir(exist_ok=True)
        write_replay(
            path,
            environment=self.job.environment.name,
            bounds=self.bounds,
            frame=frame,
            stored_frame=stored,
            trajectory=trajectory,
            options=self.job.environment.options,
        )
        return ReplayResult(index=index, position=position, same=same)

    def goal_frame(self, position: np.ndarray) -> np.ndarray:
        """The environment's own picture of an outcome ending at ``position`` (x, y).

        Raises:
            ValueError: ``position`` lies outside the environment's bounds, or the environment
                cannot render a goal.
        """
        gx, gy = (float(v) for v in np.asarray(position, dtype=np.float64).reshape(2))
        if np.isfinite(self.bounds).all():
            (x0, x1), (y0, y1) = self.bounds
            if not (x0 <= gx <= x1 and y0 <= gy <= y1):
                raise ValueError(
                    f"goal position {gx:g} {gy:g}: outside the environment's bounds "
                    f"x in [{x0:g}, {x1:g}], y in [{y0:g}, {y1:g}]"
                )
        env = self.environment
        if extra(env, "render_goal") is None:
            raise ValueError(
                f"environment {self.job.environment.name!r} cannot render a goal for a position"
            )
        return env.render_goal(np.array([gx, gy]))

    def nearest(self, frames: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Index of the archived policy nearest each goal frame in outcome space, and the
        distances."""
        if self.autoencoder is None:
            raise ValueError(
                f"goal reaching needs the run's autoencoder; method {self.job.method!r} has none"
            )
        from scipy.spatial import cKDTree

        codes = self.autoencoder.encode(np.asarray(frames, dtype=np.uint8))
        distances, indices = cKDTree(self.archive["latents"]).query(codes, k=1)
        return np.atleast_1d(indices), np.atleast_1d(distances)

    def reach(self, goal: np.ndarray, position: np.ndarray | None = None) -> ReachResult:
        """Picks and replays the archived policy whose outcome is nearest the goal frame."""
        index, distance = self.nearest(goal[None])
        reached, frame, _ = self.replay(int(index[0]))
        return ReachResult(
            index=int(index[0]),
            goal=None if position is None else np.asarray(position, dtype=np.float64),
            reached=reached,
            frame=frame,
            distance_in_code=float(distance[0]),
        )

    def evaluate_reaching(self, cells: int = 10) -> dict:
        """Goal reaching over a cells x cells grid of goal positions over the bounds: the
        distance between each goal and the position its pick reached.

        Goals the environment declares it cannot reach (``reachable``: inside the maze's
        walls) are left out.
        """
        (x0, x1), (y0, y1) = self.bounds
        xs = x0 + (np.arange(cells) + 0.5) * (x1 - x0) / cells
        ys = y0 + (np.arange(cells) + 0.5) * (y1 - y0) / cells
        goals = np.array([(x, y) for y in ys for x in xs])
        goals = goals[reachable(self.job.environment.name, goals)]
        frames = np.stack([self.goal_frame(g) for g in goals])
        indices, _ = self.nearest(frames)
        reached = self.archive["positions"][indices].astype(np.float64)
        errors = np.linalg.norm(reached - goals, axis=1)
        return {"goals": goals, "indices": indices, "reached": reached, "errors": errors}

    def save_reached(
        self, result: ReachResult, goal: np.ndarray, out: Path, *, name: str
    ) -> tuple[Path, Path]:
        """Writes the goal frame and the final frame reached into ``out`` as ``goal-NAME.png``
        and ``reached-NAME.png``: named after the goal (its image's stem, or its position),
        so that goals reached one after another keep each pair side by side and a goal's file
        is found by what the user asked for."""
        out.mkdir(parents=True, exist_ok=True)
        name = re.sub(r"[^A-Za-z0-9._-]+", "_", name).strip("._") or "goal"
        goal_file, reached = out / f"goal-{name}.png", out / f"reached-{name}.png"
        save_png(goal_file, goal)
        save_png(reached, result.frame)
        return reached, goal_file

    def reaching_figure(self, cells: int, out: Path) -> tuple[dict, Path]:
        """:meth:`evaluate_reaching`, and its errors drawn over the goals' grid in ``out``."""
        from taxons.envs.extras import ground_truth_axes
        from taxons.io.figures import heatmap_figure

        result = self.evaluate_reaching(cells)
        errors = result["errors"]
        units, _ = ground_truth_axes(self.job.environment.name)
        out.mkdir(parents=True, exist_ok=True)
        path = out / "reach-error.png"
        heatmap_figure(
            positions=result["goals"],
            bounds=self.bounds,
            grid=cells,
            environment=self.job.environment.name,
            values=errors,
            title=f"{self.job.name}: goal-reaching error, {len(errors)} goals",
            label=f"distance goal - reached ({units})",
            path=path,
        )
        return result, path

    def export(
        self,
        out: Path,
        *,
        generations: tuple[int, int] | None = None,
        indices=None,
        replace: bool = False,
    ) -> dict[str, int]:
        """Writes the archive (or the policies archived in ``generations`` A <= g < B, or the
        ``indices`` chosen) into ``out``; see its README. An earlier export there is
        replaced only with ``replace`` (:func:`clear_export`).

        Raises:
            ValueError: an empty range, or one beyond the generations the store holds.
            IndexError: an index the archive does not hold.
            FileExistsError: ``out`` holds an export (without ``replace``) or other files.
        """
        arc = self.archive
        if generations is not None:
            done = int(arc["generation"].max()) + 1 if len(self) else 0
            lo, hi = generations
            if lo >= hi:
                raise ValueError(f"an empty range {lo}:{hi} (A:B takes A <= g < B)")
            if lo >= done:
                raise ValueError(f"the store has generations 0-{done - 1} only")
        chosen = np.arange(len(self))
        if generations is not None:
            lo, hi = generations
            chosen = chosen[(arc["generation"] >= lo) & (arc["generation"] < hi)]
        if indices is not None:
            wanted = np.asarray(sorted(set(indices)), dtype=np.int64)
            for i in wanted:
                self.check_index(int(i))
            chosen = np.intersect1d(chosen, wanted)
        # what the README needs, before the first file: a failure after would leave a part
        self.environment  # noqa: B018
        clear_export(out, replace=replace)
        made = [p for p in (out, *out.parents) if not p.exists()]
        out.mkdir(parents=True, exist_ok=True)
        try:
            self._write_export(out, arc, chosen)
        except BaseException:
            # a failed export leaves nothing: not the directories it made, nor a part of it
            if made:
                shutil.rmtree(made[-1], ignore_errors=True)
            else:
                clear_export(out, replace=True)
            raise
        return {"policies": len(chosen)}

    def _write_export(self, out: Path, arc: dict, chosen: np.ndarray) -> None:
        latents = arc["latents"][chosen]
        with open(out / "archive.csv", "w", newline="") as f:
            writer = csv.writer(f)
            writer.writerow(
                ["index", "generation", "x", "y", "metric", "score"]
                + [f"latent_{k}" for k in range(latents.shape[1])]
            )
            for row, i in enumerate(chosen):
                x, y = arc["positions"][i]
                writer.writerow(
                    [
                        int(i),
                        int(arc["generation"][i]),
                        float(x),
                        float(y),
                        METRIC_NAMES[int(arc["metric"][i])],
                        float(arc["score"][i]),
                    ]
                    + [float(v) for v in latents[row]]
                )
        np.save(out / "params.npy", arc["params"][chosen])
        np.save(out / "indices.npy", chosen)
        frames_dir = out / "frames"
        frames_dir.mkdir(exist_ok=True)
        for i in chosen:
            save_png(frames_dir / f"{int(i):06d}.png", arc["frames"][i])
        if len(chosen):
            # labelled by index and generation; a small export's frames drawn twice as large
            labels = [f"#{int(i)} g{int(arc['generation'][i])}" for i in chosen]
            sheet = contact_sheet(
                arc["frames"][chosen], labels=labels, scale=2 if len(chosen) <= 400 else 1
            )
            save_png(out / "contact_sheet.png", sheet)
        wrote_heatmap = False
        if not np.isnan(self.bounds).any() and len(chosen):
            from taxons.io.figures import heatmap_figure

            grid = self.job.coverage.grid
            heatmap_figure(
                positions=arc["positions"][chosen],
                bounds=self.bounds,
                grid=grid,
                environment=self.job.environment.name,
                title=(
                    f"{self.job.name}: {len(chosen)} archived policies, coverage "
                    f"{coverage(arc['positions'][chosen], self.bounds, grid):.1f}%"
                ),
                path=out / "coverage.png",
            )
            wrote_heatmap = True
        (out / "README").write_text(_export_readme(self, chosen, latents.shape[1], wrote_heatmap))


#: every name :meth:`Repertoire.export` writes into its directory
EXPORT_OUTPUTS = (
    "archive.csv",
    "params.npy",
    "indices.npy",
    "frames",
    "contact_sheet.png",
    "coverage.png",
    "README",
)


def clear_export(out: Path, *, replace: bool) -> None:
    """Makes ``out`` ready for an export: absent or empty as it is, or, with ``replace``, an
    earlier export's files removed. Nothing is removed unless everything in ``out`` is a name
    an export writes.

    Raises:
        FileExistsError: ``out`` is not empty and ``replace`` is false, or it holds files no
            export writes (the message names up to three).
    """
    if not (out.is_dir() and any(out.iterdir())):
        return
    if not replace:
        raise FileExistsError(
            f"{out}: not empty; use --force to replace an earlier export, or another --to"
        )
    others = sorted(p.name for p in out.iterdir() if p.name not in EXPORT_OUTPUTS)
    if others:
        raise FileExistsError(
            f"{out}: holds files no export writes ({', '.join(others[:3])}); not replacing"
        )
    for name in EXPORT_OUTPUTS:
        target = out / name
        if target.is_dir():
            shutil.rmtree(target)
        else:
            target.unlink(missing_ok=True)


def _export_readme(rep: Repertoire, chosen: np.ndarray, width: int, heatmap: bool) -> str:
    job = rep.job
    heatmap_line = (
        "coverage.png      the coverage heatmap of these policies' positions, with the start.\n"
        if heatmap
        else ""
    )
    return f"""Export of the taxons store {rep.path}
job {job.name!r}: method {job.method}, environment {job.environment.name}, seed {job.seed};
{len(chosen)} of its {len(rep)} archived policies.

archive.csv       one row per policy: index (its row in the store's archive), generation it
                  was archived in, x and y (its ground-truth final position), metric and
                  score (the novelty, surprise or random score it was selected with), and
                  latent_0..latent_{width - 1} (its outcome descriptor).
params.npy        float32 ({len(chosen)}, {rep.environment.spec.param_count}): the policies'
                  parameters, in the rows of archive.csv; numpy.load reads it.
indices.npy       the store indices of those rows.
frames/NNNNNN.png each policy's final 64x64 frame, named by its index.
contact_sheet.png all those frames in one picture, row by row in index order, each labelled
                  "#index gGENERATION".
{heatmap_line}
Replay one with: taxons replay {rep.path} INDEX
"""
