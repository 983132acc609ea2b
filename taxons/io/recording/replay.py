"""A replayed policy's recording: its trajectory over the environment's map, and its final
frame beside the stored one."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from taxons.envs.extras import ground_truth_axes
from taxons.io.recording.blueprint import axes_words
from taxons.io.recording.files import flush_recording, import_rerun
from taxons.io.recording.world import log_world

__all__ = ["write_replay"]


def write_replay(
    path: Path,
    *,
    environment: str,
    bounds: np.ndarray | None,
    frame: np.ndarray,
    stored_frame: np.ndarray,
    trajectory: np.ndarray | None,
    options: dict | None = None,
) -> None:
    """Writes a replayed policy's recording to ``path``, with a blueprint of its own
    (``options``: the job's environment options, for the arena's picture).

    ``replay/world``: the trajectory (``replay/world/trajectory``) and the position along it
    (``replay/world/position``, on a ``step`` timeline) over the environment's map and axes, in
    ground-truth units; ``replay/final_frame`` and ``replay/stored_frame``: the replayed and the
    archived final frames, each in a view of its own (in pixels, which are not world units).

    Raises:
        OSError: the file could not be written.
    """
    rr = import_rerun()
    import rerun.blueprint as rrb

    stream = rr.RecordingStream("taxons-replay")
    world = []
    if bounds is not None and not np.isnan(bounds).any():
        units, y_down = ground_truth_axes(environment)
        axes = axes_words(units, y_down)
        world = [
            rrb.Spatial2DView(
                origin="/",
                contents=["/replay/world/**"],
                name=f"trajectory (ground truth; {axes})",
            )
        ]
    blueprint = rrb.Blueprint(
        rrb.Horizontal(
            *world,
            rrb.Vertical(
                rrb.Spatial2DView(origin="replay/final_frame", name="final frame, replayed"),
                rrb.Spatial2DView(origin="replay/stored_frame", name="final frame, as stored"),
            ),
            column_shares=[2, 1] if world else None,
        ),
        collapse_panels=True,
    )
    stream.save(str(path), default_blueprint=blueprint)
    if world:
        log_world(stream, rr, environment, np.asarray(bounds), root="replay/world", options=options)
    stream.log("replay/final_frame", rr.Image(frame), static=True)
    stream.log("replay/stored_frame", rr.Image(stored_frame), static=True)
    if trajectory is not None and len(trajectory):
        # sized from the bounds, as the repertoire's points are
        radius = float(np.max(np.diff(bounds, axis=1))) / 150 if world else 2.0
        stream.log(
            "replay/world/trajectory",
            rr.LineStrips2D([trajectory], radii=radius / 3, colors=[[40, 90, 220]]),
            static=True,
        )
        for t, point in enumerate(trajectory):
            stream.set_time("step", sequence=t)
            stream.log("replay/world/position", rr.Points2D([point], radii=radius))
    flush_recording(stream, path)
    stream.disconnect()
