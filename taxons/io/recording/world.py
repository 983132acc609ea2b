"""The ground truth's picture in a recording (the maze's walls or the arena from above, its
outline and axes), shared by a run's recording and a replay's, and the colours and spread the
world and outcome-space views are drawn with."""

from __future__ import annotations

import numpy as np

from taxons.envs.extras import arena_picture, arena_style, ground_truth_axes, obstacle_map

__all__ = ["direction_colours", "log_world", "relative_spread"]


def log_world(
    stream,
    rr,
    environment: str,
    bounds: np.ndarray,
    root: str = "world",
    options: dict | None = None,
) -> None:
    """Logs the ground-truth space's picture and axes under ``root`` (static); ``options`` are
    the job's environment options, with which the arena's picture is drawn.

    ``root/map`` is the maze's walls (one pixel per world unit, so positions fall on the
    picture as they are) or the arena seen from above (the ant's floor, the kuka's table, from
    the environment's ``arena_picture``), with ``root/outline`` its bounds; ``root/axes`` two
    labelled arrows along x and y on the edges that meet at the bounds' first corner, and both
    corners' coordinates, since rerun's 2-D views draw no axes of their own. Where y points up
    (the ant, the kuka), ``root`` is flipped so that the view shows what the frames show.
    """
    _, y_down = ground_truth_axes(environment)
    if not y_down:
        stream.log(root, rr.Transform3D(scale=[1, -1, 1]), static=True)
    if not _log_walls(stream, rr, environment, bounds, root):
        _log_arena(stream, rr, environment, bounds, root, options)
    _log_axes(stream, rr, bounds, root)


def _log_image_over(stream, rr, path: str, image: np.ndarray, bounds: np.ndarray) -> None:
    """``image`` at ``path``, scaled and placed over the bounds."""
    (x0, x1), (y0, y1) = bounds
    rows, columns = image.shape[:2]
    stream.log(
        path,
        rr.Transform3D(translation=[x0, y0, 0], scale=[(x1 - x0) / columns, (y1 - y0) / rows, 1]),
        static=True,
    )
    stream.log(path, rr.Image(image), static=True)


def _log_walls(stream, rr, environment: str, bounds: np.ndarray, root: str) -> bool:
    """The environment's walls as ``root/map``; False where it has none."""
    (x0, x1), (y0, y1) = bounds
    # one pixel per ground-truth unit where the bounds are that large (the maze: positions
    # fall on the picture as they are), else 500 pixels placed over the bounds
    span = max(x1 - x0, y1 - y0)
    side = int(round(span)) if span >= 100 else 500
    walls = obstacle_map(environment, side)
    if walls is None:
        return False
    image = np.where(walls[:, :, None] > 0, 40, 245).astype(np.uint8).repeat(3, axis=2)
    if side != span or x0 != 0 or y0 != 0:
        _log_image_over(stream, rr, f"{root}/map", image, bounds)
    else:
        stream.log(f"{root}/map", rr.Image(image), static=True)
    return True


def _log_arena(
    stream, rr, environment: str, bounds: np.ndarray, root: str, options: dict | None
) -> None:
    """The arena from above (else its floor's colour) as ``root/map``, so the points sit on
    the arena as the frames show it, not on the viewer's black; its bounds, and the region
    where an episode ends, as ``root/outline``."""
    (x0, x1), (y0, y1) = bounds
    floor, region = arena_style(environment)
    picture = arena_picture(environment, 500, options)
    if picture is not None:
        # faded towards white: the robot in its start pose (the ant is some 1.5 m across)
        # is a background here, and at full colour it hid the outcomes near the start
        picture = (0.35 * picture + 0.65 * 255).astype(np.uint8)
    if picture is None and floor is not None:
        picture = np.full((2, 2, 3), floor, np.uint8)
    if picture is not None:
        _log_image_over(stream, rr, f"{root}/map", picture, bounds)
    mins, sizes, colours, labels = [[x0, y0]], [[x1 - x0, y1 - y0]], [[120, 120, 120]], [""]
    if region is not None:
        (r0, r1), (s0, s1) = region
        mins.append([r0, s0])
        sizes.append([r1 - r0, s1 - s0])
        colours.append([200, 90, 40])
        labels.append("episode ends here")
    stream.log(
        f"{root}/outline",
        rr.Boxes2D(
            mins=mins,
            sizes=sizes,
            colors=colours,
            labels=labels if region is not None else None,
            show_labels=region is not None,
        ),
        static=True,
    )


def _log_axes(stream, rr, bounds: np.ndarray, root: str) -> None:
    """Two labelled arrows along x and y, and the bounds' corners with their coordinates."""
    (x0, x1), (y0, y1) = bounds
    span = max(x1 - x0, y1 - y0)
    stream.log(
        f"{root}/axes",
        rr.Arrows2D(
            # from the middles of two edges: rerun puts a label at the arrow's start, and at
            # the corner it would sit on the corner's coordinates
            origins=[[x0 + 0.375 * (x1 - x0), y0], [x0, y0 + 0.375 * (y1 - y0)]],
            vectors=[[0.25 * (x1 - x0), 0], [0, 0.25 * (y1 - y0)]],
            labels=["x", "y"],
            # dark enough for the label's white text, which rerun draws on the arrow's colour
            colors=[[170, 70, 10], [20, 90, 180]],
            radii=span / 400,
            show_labels=True,
        ),
        static=True,
    )
    stream.log(
        f"{root}/axes/corners",
        rr.Points2D(
            [[x0, y0], [x1, y1]],
            labels=[f"({x0:g}, {y0:g})", f"({x1:g}, {y1:g})"],
            radii=span / 150,
            colors=[[230, 230, 230]],
            show_labels=True,
        ),
        static=True,
    )


def direction_colours(positions: np.ndarray, start, bounds: np.ndarray) -> np.ndarray:
    """uint8 (N, 3) colours of outcomes: the hue the direction from ``start`` to each, the
    brightness its distance (dark near the start), so that the projection of the codes, drawn
    in the same colours, can be read against the ground truth."""
    import matplotlib.colors

    d = np.asarray(positions, dtype=np.float64) - np.asarray(start, dtype=np.float64)
    hue = (np.arctan2(d[:, 1], d[:, 0]) / (2 * np.pi)) % 1.0
    reach = float(np.max(bounds[:, 1] - bounds[:, 0]))
    value = 0.35 + 0.65 * np.clip(np.linalg.norm(d, axis=1) / (0.5 * reach), 0, 1)
    hsv = np.stack([hue, np.full_like(hue, 0.85), value], axis=1)
    return (matplotlib.colors.hsv_to_rgb(hsv) * 255).astype(np.uint8)


def relative_spread(codes: np.ndarray) -> np.ndarray:
    """Each code dimension's std / (|mean| + std) over ``codes``: about 1 for a dimension
    spread around 0, near 0 for one stuck at a value (a collapsed code), whatever the code's
    scale."""
    std = codes.std(axis=0)
    return std / np.maximum(np.abs(codes.mean(axis=0)) + std, 1e-12)
