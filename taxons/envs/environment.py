"""The environment interface: what the search needs from a simulator, and how one is found.

An environment turns a batch of policy parameter vectors into the final observation of each
episode (a 64x64 RGB frame) and the ground-truth outcome (a 2-D position) that only the coverage
metric ever sees. The search never imports a simulator: a job names an environment, each worker
process builds it once with :func:`make_environment`, and the main process asks it only for its
static facts (:class:`EnvironmentSpec`).

Writing a new environment takes a class with the attributes and methods of :class:`Environment`,
whose options are keyword-only constructor arguments (the job's ``[environment]`` keys),
registered under a name (``register("my-env", "my_package.module:MyEnv")``) or named directly in
the job file as ``"my_package.module:MyEnv"``. Environments are built inside the workers from that
name and the job's options, never pickled, so they may hold simulator handles.

Beyond what the search needs, an environment may declare what else it can do, as optional
members of :class:`Environment` (the tools that use them ask for them, never for a name):

- ``position_units`` and ``y_down`` (class attributes): the ground truth's units and whether
  its y axis points down, as in an image (the maze), so that plots match the frames;
- ``obstacle_map(size)`` (static): the fixed obstacles over the bounds as a (size, size) float
  array of coverage in [0, 1], rows along y from the bounds' first y, drawn under plots;
- ``reachable(points)`` (static): which ground-truth (x, y) points an episode can end at by
  construction (the maze's robot cannot end inside a wall), for goal-reaching grids;
- ``rollout(params, record=True)``: the final states and each episode's (x, y) trajectory
  (B, T, 2), for replays;
- ``render_goal(position)``: the final frame of an episode ending at ``position``, for goal
  reaching.

The class-level ones are read from the class (:func:`environment_class`), so the main process
need not build a simulator to draw a plot.
"""

from __future__ import annotations

import importlib
import inspect
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

from taxons.util.allowed import allowed_modules

__all__ = [
    "FRAME_SHAPE",
    "Environment",
    "EnvironmentSpec",
    "Outcome",
    "UnknownEnvironmentError",
    "environment_class",
    "ground_truth_axes",
    "make_environment",
    "options_with_defaults",
    "arena_style",
    "obstacle_map",
    "start_position",
    "arena_picture",
    "reachable",
    "register",
    "registered_environments",
    "resolve_environment",
]

#: Shape of every final observation: the paper's autoencoder takes 64x64 RGB images.
FRAME_SHAPE = (64, 64, 3)


@dataclass(frozen=True)
class Outcome:
    """What a batch of episodes produced.

    Attributes:
        frames: uint8 array (B, 64, 64, 3), the final observation of each episode.
        positions: float32 array (B, 2), the ground-truth final (x, y) of each episode. It is
            used for coverage only; no search method other than ``ns`` may look at it.
    """

    frames: np.ndarray
    positions: np.ndarray


@dataclass(frozen=True)
class EnvironmentSpec:
    """The static facts about an environment that the main process needs.

    Attributes:
        name: the registered name.
        param_count: length P of a policy parameter vector.
        bounds: float64 array ((x_min, x_max), (y_min, y_max)) of the ground-truth outcome
            space; coverage is measured on a grid over it. None when the environment has no
            ground truth: its positions are NaN and the run reports no coverage.
        param_limit: parameters are kept in [-param_limit, param_limit] by the mutation.
    """

    name: str
    param_count: int
    bounds: np.ndarray | None
    param_limit: float


@runtime_checkable
class Environment(Protocol):
    """A simulator the search can drive. Built once per worker process.

    Implementations must be deterministic: the same parameter vector always gives the same
    frame and position, whatever else is in the batch, so that results do not depend on how the
    population is split between workers.
    """

    spec: EnvironmentSpec

    def initial_params(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """Draws ``n`` random policies, float32 (n, P), from the environment's prior."""
        ...

    def evaluate(self, params: np.ndarray) -> Outcome:
        """Runs one episode per row of ``params`` (float32 (B, P)) and returns the outcomes."""
        ...

    # Optional members (module docstring): position_units, y_down, obstacle_map(size),
    # reachable(points), rollout(params, record=True), render_goal(position). A Protocol
    # cannot mark members optional, so they are documented here and looked up with getattr.


_REGISTRY: dict[str, str] = {
    "maze": "taxons.envs.maze:HardMaze",
    "ant": "taxons.envs.ant:Ant",
    "kuka": "taxons.envs.kuka:Kuka",
    "gym": "taxons.envs.gym:GymEnvironment",
}


class UnknownEnvironmentError(ValueError):
    """Raised when a job names an environment that is neither registered nor importable."""


def register(name: str, target: str) -> None:
    """Registers ``target`` (``"package.module:Class"``) under ``name``."""
    _REGISTRY[name] = target


def registered_environments() -> list[str]:
    """The names that :func:`make_environment` accepts without a ``module:Class`` path."""
    return sorted(_REGISTRY)


def resolve_environment(name: str, *, stored: bool = False) -> Any:
    """The class registered as ``name``, or named by a ``module:Class`` path.

    ``stored``: the name was read from a store or a run digest. Importing a module runs its
    code, so such a ``module:Class`` is imported only where the user allowed its module
    (:func:`taxons.util.allowed.allow_module`: a job file they passed, ``--allow-module``, or
    a run they started from Python) or it is taxons's own.
    """
    target = _REGISTRY.get(name, name)
    if ":" not in target:
        raise UnknownEnvironmentError(
            f"unknown environment {name!r}: known are {', '.join(registered_environments())} "
            "(or give 'package.module:Class')"
        )
    module_name, _, attr = target.partition(":")
    if not module_name or not attr:
        raise UnknownEnvironmentError(
            f"environment {name!r}: expected 'package.module:Class', both parts named"
        )
    own = module_name == "taxons" or module_name.startswith("taxons.")
    if stored and name not in _REGISTRY and not own and module_name not in allowed_modules():
        raise UnknownEnvironmentError(
            f"environment {name!r}: taxons imports no module you did not name, and "
            f"{module_name!r} was not (pass --allow-module {module_name}, or start from the "
            "job file, to import it)"
        )
    try:
        module = importlib.import_module(module_name)
        return getattr(module, attr)
    except (ImportError, AttributeError) as exc:
        raise UnknownEnvironmentError(f"environment {name!r} cannot be loaded: {exc}") from exc


def make_environment(
    name: str, options: dict[str, Any] | None = None, *, stored: bool = False
) -> Environment:
    """Builds the environment ``name`` with the job's ``options``.

    Raises:
        UnknownEnvironmentError: ``name`` is not registered and not an importable
            ``module:Class``, or (``stored``) one whose module the user did not allow.
        ValueError: an option is unknown or out of range (the environment's own message).
    """
    cls = resolve_environment(name, stored=stored)
    return cls(**(options or {}))


def environment_class(name: str) -> type | None:
    """The class of environment ``name``, or None where it cannot be loaded here (a store
    made with an environment this machine lacks, or whose module the user did not allow,
    still reports, without its extras)."""
    try:
        return resolve_environment(name, stored=True)
    except UnknownEnvironmentError:
        return None


def options_with_defaults(name: str, options: dict[str, Any]) -> dict[str, Any]:
    """The job's ``options`` with every keyword-only option that the constructor of
    environment ``name`` gives a default and ``options`` leaves out, at that default: two
    jobs that differ only in spelling a default out build the same environment. ``options``
    as they are where the class cannot be loaded here or has no signature."""
    cls = environment_class(name)
    try:
        params = inspect.signature(cls).parameters.values() if cls is not None else ()
    except (TypeError, ValueError):
        params = ()
    defaults = {
        p.name: p.default
        for p in params
        if p.kind is inspect.Parameter.KEYWORD_ONLY and p.default is not inspect.Parameter.empty
    }
    return {**defaults, **options}


def ground_truth_axes(name: str) -> tuple[str, bool]:
    """The units of environment ``name``'s ground-truth (x, y), and whether y points down."""
    cls = environment_class(name)
    return getattr(cls, "position_units", "ground-truth units"), bool(getattr(cls, "y_down", False))


def start_position(name: str) -> tuple[float, float] | None:
    """Where environment ``name``'s outcomes start (the robot's or the object's (x, y)), for
    figures to mark, or None where it declares none."""
    start = getattr(environment_class(name), "start_position", None)
    return None if start is None else (float(start[0]), float(start[1]))


def arena_style(name: str) -> tuple[tuple[int, int, int] | None, np.ndarray | None]:
    """How figures draw environment ``name``'s arena: the floor's RGB colour over the bounds and
    the ((x0, x1), (y0, y1)) region at whose edge an episode ends, each None where it declares
    none."""
    cls = environment_class(name)
    colour = getattr(cls, "floor_colour", None)
    region = getattr(cls, "end_region", None)
    return (
        None if colour is None else tuple(int(c) for c in colour),
        None if region is None else np.asarray(region, dtype=np.float64),
    )


def arena_picture(name: str, size: int, options: dict[str, Any] | None = None) -> np.ndarray | None:
    """Environment ``name``'s arena seen from above over its bounds, drawn by
    ``arena_picture(size)`` of the environment built with the job's ``options`` (its defaults
    where None): (rows, columns, 3) uint8, rows along y from the bounds' first y, columns along
    x, the longer side ``size``; None where it draws none."""
    if not callable(getattr(environment_class(name), "arena_picture", None)):
        return None
    environment = make_environment(name, options, stored=True)
    try:
        return np.asarray(environment.arena_picture(size), dtype=np.uint8)
    finally:
        close = getattr(environment, "close", None)
        if close is not None:
            close()


def obstacle_map(name: str, size: int) -> np.ndarray | None:
    """Environment ``name``'s fixed obstacles over its bounds, (size, size) in [0, 1] with
    rows along y, or None where it declares none."""
    draw = getattr(environment_class(name), "obstacle_map", None)
    return None if draw is None else np.asarray(draw(size), dtype=np.float64)


def reachable(name: str, points: np.ndarray) -> np.ndarray:
    """Which of ``points`` (N, 2) an episode of environment ``name`` can end at (all, where
    it declares nothing)."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    check = getattr(environment_class(name), "reachable", None)
    return np.ones(len(points), bool) if check is None else np.asarray(check(points), bool)
