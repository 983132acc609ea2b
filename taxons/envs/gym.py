"""Any gymnasium environment that renders ``rgb_array`` frames, as a taxons environment.

A job names the gymnasium id, a policy form and, optionally, where the ground truth comes from:

.. code-block:: toml

    [environment]
    name = "gym"
    id = "Reacher-v5"              # any registered gymnasium id
    policy = "linear"             # or "mlp" (one tanh hidden layer of `hidden` units)
    position = "body:fingertip"   # or "package.module:function", or leave it out
    bounds = [[-0.21, 0.21], [-0.21, 0.21]]
    make = { width = 64, height = 64 }   # extra keyword arguments for gymnasium.make

Policies are closed-loop: the flattened observation goes through the policy's net (tanh
outputs), and the outputs are mapped onto a ``Box`` action space's bounds (each output's
[-1, 1] onto [low, high], or used as they are where a bound is infinite) or, for a ``Discrete``
space, the largest output picks the action. Parameters are kept in [-5, 5] and drawn from
N(0, ``init_std``).

Each episode starts from ``env.reset(seed=reset_seed)``, so a policy always meets the same
initial state and replays exactly, and runs until the environment terminates or truncates it
(or ``steps``, where given). The final observation is ``env.render()`` after the last step,
resized to 64x64 (box filter) when the environment renders at another size.

``position`` says what the coverage metric measures: ``"body:NAME"`` is the (x, y) of a body of
a MuJoCo-based environment (``env.unwrapped.data.body(NAME).xpos``), and
``"package.module:function"`` names a function taking the unwrapped environment after the
episode and returning (x, y). It needs ``bounds``. Without ``position`` the run has no
coverage: it is reported as not available, and the search itself is unchanged, since TAXONS
never looks at the ground truth.
"""

from __future__ import annotations

import importlib
import os
from collections.abc import Callable
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

from taxons.envs.environment import FRAME_SHAPE, EnvironmentSpec, Outcome  # noqa: E402

__all__ = ["GymEnvironment", "resolve_position"]

GENE_LIMIT = 5.0
POLICIES = ("linear", "mlp")


def _import_gymnasium():
    try:
        import gymnasium
    except ImportError:
        raise ValueError("environment 'gym' needs gymnasium: pip install 'taxons[gym]'") from None
    return gymnasium


def resolve_position(position: str) -> Callable[[Any], Any]:
    """The ground-truth function named by ``position`` (see the module's docstring)."""
    if position.startswith("body:"):
        body = position.removeprefix("body:")

        def body_xy(env: Any) -> np.ndarray:
            return np.asarray(env.data.body(body).xpos[:2])

        return body_xy
    module_name, sep, attr = position.partition(":")
    if not sep:
        raise ValueError(
            f"environment.position must be 'body:NAME' or 'package.module:function', "
            f"got {position!r}"
        )
    try:
        return getattr(importlib.import_module(module_name), attr)
    except (ImportError, AttributeError) as exc:
        raise ValueError(f"environment.position {position!r} cannot be loaded: {exc}") from None


class GymEnvironment:
    """A gymnasium environment (registered as ``"gym"``).

    Args:
        id: the gymnasium environment id.
        policy: ``"linear"`` (observation -> action, with biases) or ``"mlp"``.
        hidden: hidden units of the ``"mlp"`` policy.
        position: where the ground-truth (x, y) comes from, or None for no coverage.
        bounds: ((x_min, x_max), (y_min, y_max)) of the coverage grid; needs ``position``.
        steps: cap on the episode's steps (None: the environment's own limit).
        reset_seed: the seed of every episode's ``reset``.
        init_std: standard deviation of the normal prior of the parameters.
        make: extra keyword arguments for ``gymnasium.make``.
    """

    def __init__(
        self,
        *,
        id: str,
        policy: str = "linear",
        hidden: int = 16,
        position: str | None = None,
        bounds: list[list[float]] | None = None,
        steps: int | None = None,
        reset_seed: int = 0,
        init_std: float = 1.0,
        make: dict[str, Any] | None = None,
    ):
        if policy not in POLICIES:
            raise ValueError(f"environment.policy must be one of {POLICIES}, got {policy!r}")
        if not isinstance(hidden, int) or isinstance(hidden, bool) or hidden < 1:
            raise ValueError(f"environment.hidden must be a positive integer, got {hidden!r}")
        if steps is not None and (not isinstance(steps, int) or steps < 1):
            raise ValueError(f"environment.steps must be a positive integer, got {steps!r}")
        if (position is None) != (bounds is None):
            raise ValueError("environment.position and environment.bounds go together")
        if bounds is not None:
            bounds = np.asarray(bounds, dtype=np.float64)
            if bounds.shape != (2, 2) or not np.all(bounds[:, 0] < bounds[:, 1]):
                raise ValueError(
                    "environment.bounds must be [[x_min, x_max], [y_min, y_max]] with min < max"
                )
        gymnasium = _import_gymnasium()
        try:
            self.env = gymnasium.make(id, render_mode="rgb_array", **(make or {}))
        except gymnasium.error.Error as exc:
            raise ValueError(f"environment.id {id!r}: {exc}") from None
        self.position = resolve_position(position) if position is not None else None
        obs_space, act_space = self.env.observation_space, self.env.action_space
        self.n_obs = int(np.prod(obs_space.shape))
        if isinstance(act_space, gymnasium.spaces.Discrete):
            self.n_act, self.discrete = int(act_space.n), True
        elif isinstance(act_space, gymnasium.spaces.Box):
            self.n_act, self.discrete = int(np.prod(act_space.shape)), False
            low, high = act_space.low.ravel(), act_space.high.ravel()
            finite = np.isfinite(low) & np.isfinite(high)
            self._centre = np.where(finite, (low + high) / 2, 0.0)
            self._half = np.where(finite, (high - low) / 2, 1.0)
        else:
            raise ValueError(f"environment {id!r}: unsupported action space {act_space}")
        self.policy, self.hidden = policy, hidden
        self.layers = (
            [(self.n_obs, self.n_act)]
            if policy == "linear"
            else [(self.n_obs, hidden), (hidden, self.n_act)]
        )
        self.steps, self.reset_seed, self.init_std = steps, reset_seed, float(init_std)
        self._rendered = False
        self.spec = EnvironmentSpec(
            name=f"gym:{id}",
            param_count=sum((i + 1) * o for i, o in self.layers),
            bounds=bounds,
            param_limit=GENE_LIMIT,
        )

    def initial_params(self, rng: np.random.Generator, n: int) -> np.ndarray:
        draws = rng.normal(0.0, self.init_std, size=(n, self.spec.param_count))
        return np.clip(draws, -GENE_LIMIT, GENE_LIMIT).astype(np.float32)

    def act(self, params: np.ndarray, observation: Any) -> Any:
        """The action of the policy ``params`` (P,) for one observation."""
        x = np.asarray(observation, dtype=np.float64).ravel()
        offset = 0
        for n_in, n_out in self.layers:
            w = params[offset : offset + n_in * n_out].reshape(n_out, n_in)
            b = params[offset + n_in * n_out : offset + (n_in + 1) * n_out]
            x = np.tanh(w @ x + b)
            offset += (n_in + 1) * n_out
        if self.discrete:
            return int(np.argmax(x))
        shape = self.env.action_space.shape
        return (self._centre + self._half * x).reshape(shape).astype(self.env.action_space.dtype)

    def episode(self, params: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Runs one episode; returns its final frame and ground-truth (x, y) (NaN without)."""
        params = np.asarray(params, dtype=np.float32).astype(np.float64)
        if not self._rendered:
            # gymnasium's MuJoCo renderer sets its camera up during the first render, so the
            # first frame of a fresh environment differs from every later one: draw one and
            # drop it, so that a policy's frame does not depend on what its worker ran before
            self.env.reset(seed=self.reset_seed)
            self.env.render()
            self._rendered = True
        observation, _ = self.env.reset(seed=self.reset_seed)
        t = 0
        while True:
            observation, _, terminated, truncated, _ = self.env.step(self.act(params, observation))
            t += 1
            if terminated or truncated or (self.steps is not None and t >= self.steps):
                break
        frame = _to_frame(self.env.render())
        if self.position is None:
            return frame, np.full(2, np.nan)
        return frame, np.asarray(self.position(self.env.unwrapped), dtype=np.float64)[:2]

    def evaluate(self, params: np.ndarray) -> Outcome:
        params = np.asarray(params, dtype=np.float32)
        if params.ndim != 2 or params.shape[1] != self.spec.param_count:
            raise ValueError(
                f"{self.spec.name} policies have {self.spec.param_count} parameters, "
                f"got {params.shape}"
            )
        frames = np.empty((len(params), *FRAME_SHAPE), dtype=np.uint8)
        positions = np.empty((len(params), 2), dtype=np.float32)
        for b, row in enumerate(params):
            frames[b], positions[b] = self.episode(row)
        return Outcome(frames=frames, positions=positions)

    def close(self) -> None:
        self.env.close()


def _to_frame(image: np.ndarray) -> np.ndarray:
    """An RGB(A) image of any size as a uint8 (64, 64, 3) frame."""
    image = np.asarray(image)[..., :3]
    if image.shape == FRAME_SHAPE:
        return image.astype(np.uint8)
    from PIL import Image

    resized = Image.fromarray(image.astype(np.uint8)).resize(
        (FRAME_SHAPE[1], FRAME_SHAPE[0]), Image.Resampling.BOX
    )
    return np.asarray(resized, dtype=np.uint8)
