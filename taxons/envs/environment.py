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

Beyond what the search needs, an environment may declare what else it can do (its axes'
units, obstacles, a start, an arena picture, replays, goal frames): those extras are listed
once, in :data:`taxons.envs.extras.EXTRAS`, and looked up there. The registry that turns a name
into a class is :mod:`taxons.envs.registry`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

__all__ = ["FRAME_SHAPE", "Environment", "EnvironmentSpec", "Outcome"]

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

