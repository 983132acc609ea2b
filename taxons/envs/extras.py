"""What an environment may declare beyond what the search needs, listed once (:data:`EXTRAS`),
and the one place they are looked up: the tools that use them (figures, recordings, replays,
goal reaching) ask for an extra, never for an environment's name.

Class-level extras are read from the class (:func:`~taxons.envs.registry.environment_class`),
so the main process need not build a simulator to draw a plot; an environment built for the
purpose is asked for the others.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from taxons.envs.registry import environment_class, make_environment

__all__ = [
    "EXTRAS",
    "Extra",
    "arena_picture",
    "arena_style",
    "extra",
    "extras_table",
    "ground_truth_axes",
    "obstacle_map",
    "reachable",
    "start_position",
]


@dataclass(frozen=True)
class Extra:
    """One optional member of an environment.

    Attributes:
        name: the member's name on the class.
        kind: ``"attribute"`` (a class attribute), ``"static"`` (a static or class method,
            called on the class) or ``"method"`` (called on a built environment).
        signature: how it is read or called.
        purpose: what it gives and who uses it.
    """

    name: str
    kind: str
    signature: str
    purpose: str


EXTRAS: tuple[Extra, ...] = (
    Extra(
        "position_units",
        "attribute",
        "str",
        "the ground truth's units (default \"ground-truth units\"): every plot's axis words",
    ),
    Extra(
        "y_down",
        "attribute",
        "bool",
        "y drawn down where the frames show it so (the maze; default False), in every plot and "
        "recording",
    ),
    Extra(
        "start_position",
        "attribute",
        "(x, y)",
        "where outcomes start (the robot's or the object's position), marked on figures and views",
    ),
    Extra(
        "floor_colour",
        "attribute",
        "(r, g, b)",
        "the floor's colour over the bounds in the recording's world views, where there is no "
        "arena_picture",
    ),
    Extra(
        "end_region",
        "attribute",
        "((x0, x1), (y0, y1))",
        "the border at which an episode ends, outlined in the recording's world views",
    ),
    Extra(
        "obstacle_map",
        "static",
        "obstacle_map(size) -> (size, size) float in [0, 1]",
        "the fixed obstacles over the bounds, rows along y, under the repertoire (recording) and "
        "the heatmaps (report, export)",
    ),
    Extra(
        "reachable",
        "static",
        "reachable(points (N, 2)) -> bool (N,)",
        "which ground-truth points an episode can end at: `taxons reach --evaluate` leaves out the"
        " others",
    ),
    Extra(
        "arena_picture",
        "method",
        "arena_picture(size) -> uint8 (rows, columns, 3)",
        "the arena from above over the bounds, rows along y, the longer side size: under the "
        "recording's world views (the ant's floor, the kuka's table)",
    ),
    Extra(
        "rollout",
        "method",
        "rollout(params, record=True) -> (states, trajectories (B, T, 2))",
        "final states and each episode's (x, y) track: replays draw the trajectory",
    ),
    Extra(
        "render_goal",
        "method",
        "render_goal(position) -> uint8 (64, 64, 3)",
        "the final frame of an episode ending at position: goal reaching by position",
    ),
    Extra("close", "method", "close()", "frees the simulator (a built environment's last call)"),
)
_BY_NAME = {e.name: e for e in EXTRAS}


def extra(target: Any, name: str, default: Any = None) -> Any:
    """The extra ``name`` of ``target`` (an environment class, a built environment or None),
    or ``default`` where it declares none.

    Raises:
        KeyError: ``name`` is not one of :data:`EXTRAS` (a lookup the list does not name).
    """
    if name not in _BY_NAME:
        raise KeyError(f"{name!r} is not an environment extra (taxons.envs.extras.EXTRAS)")
    return default if target is None else getattr(target, name, default)


def extras_table() -> str:
    """:data:`EXTRAS` as a markdown table, as ``docs/environments.md`` gives it."""
    lines = ["| extra | kind | read or called as | what it is for |", "| --- | --- | --- | --- |"]
    lines += [f"| `{e.name}` | {e.kind} | `{e.signature}` | {e.purpose} |" for e in EXTRAS]
    return "\n".join(lines) + "\n"


def ground_truth_axes(name: str) -> tuple[str, bool]:
    """The units of environment ``name``'s ground-truth (x, y), and whether y points down."""
    cls = environment_class(name)
    return extra(cls, "position_units", "ground-truth units"), bool(extra(cls, "y_down", False))


def start_position(name: str) -> tuple[float, float] | None:
    """Where environment ``name``'s outcomes start (the robot's or the object's (x, y)), for
    figures to mark, or None where it declares none."""
    start = extra(environment_class(name), "start_position")
    return None if start is None else (float(start[0]), float(start[1]))


def arena_style(name: str) -> tuple[tuple[int, int, int] | None, np.ndarray | None]:
    """How figures draw environment ``name``'s arena: the floor's RGB colour over the bounds and
    the ((x0, x1), (y0, y1)) region at whose edge an episode ends, each None where it declares
    none."""
    cls = environment_class(name)
    colour, region = extra(cls, "floor_colour"), extra(cls, "end_region")
    return (
        None if colour is None else tuple(int(c) for c in colour),
        None if region is None else np.asarray(region, dtype=np.float64),
    )


def arena_picture(name: str, size: int, options: dict[str, Any] | None = None) -> np.ndarray | None:
    """Environment ``name``'s arena seen from above over its bounds, drawn by
    ``arena_picture(size)`` of the environment built with the job's ``options`` (its defaults
    where None): (rows, columns, 3) uint8, rows along y from the bounds' first y, columns along
    x, the longer side ``size``; None where it draws none."""
    if not callable(extra(environment_class(name), "arena_picture")):
        return None
    environment = make_environment(name, options, stored=True)
    try:
        return np.asarray(environment.arena_picture(size), dtype=np.uint8)
    finally:
        close = extra(environment, "close")
        if close is not None:
            close()


def obstacle_map(name: str, size: int) -> np.ndarray | None:
    """Environment ``name``'s fixed obstacles over its bounds, (size, size) in [0, 1] with
    rows along y, or None where it declares none."""
    draw = extra(environment_class(name), "obstacle_map")
    return None if draw is None else np.asarray(draw(size), dtype=np.float64)


def reachable(name: str, points: np.ndarray) -> np.ndarray:
    """Which of ``points`` (N, 2) an episode of environment ``name`` can end at (all, where
    it declares nothing)."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    check = extra(environment_class(name), "reachable")
    return np.ones(len(points), bool) if check is None else np.asarray(check(points), bool)
