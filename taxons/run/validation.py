"""What is checked before a run writes anything: the job's environment (known, allowed, taking
its options, a whole environment), the backend and the machine's resources, each problem one
:class:`RunError` with the CLI's message and exit code."""

from __future__ import annotations

import inspect

from taxons.core.config import MAX_STEPS
from taxons.core.job import Job, JobError
from taxons.envs.environment import Environment, EnvironmentSpec
from taxons.envs.registry import UnknownEnvironmentError, make_environment, resolve_environment
from taxons.run.ray_pool import RayMissingError, require_ray
from taxons.run.resources import check_resources
from taxons.util.allowed import allow_module

__all__ = ["RunError", "check_environment", "validate"]


class RunError(Exception):
    """A run that cannot start or go on, with the CLI's one-line message and exit code.

    Attributes:
        message: what went wrong, naming the file, key or store.
        code: 2 for what the user can fix before anything runs (a bad job, a store in use
            or damaged), 1 for a run that failed midway (the pool, the disk).
        abrupt: the process must leave without the interpreter's teardown: after a failed
            write, HDF5 (a broken store) and rerun (a stopped file writer) would try their
            writes again there, HDF5 crashing the process and rerun waiting for ever.
    """

    def __init__(self, message: str, *, code: int = 2, abrupt: bool = False):
        super().__init__(message)
        self.message, self.code, self.abrupt = message, code, abrupt


def check_environment(job: Job, source: str, *, stored: bool = False) -> Environment:
    """Builds the job's environment in this process to validate its options.

    ``stored``: the job was read from a store or a digest, whose ``module:Class`` environment
    is imported only where the user allowed its module (:func:`resolve_environment`). A job
    the caller gave (a job file, a script's job) allows its own module.

    Raises:
        JobError: the environment is unknown, not allowed, or rejects its options.
    """
    env = job.environment
    steps = env.options.get("steps")
    if isinstance(steps, int) and not isinstance(steps, bool) and steps > MAX_STEPS:
        raise JobError(
            f"{source}: environment.steps: {steps} is more than the most an episode may have, "
            f"{MAX_STEPS}"
        )
    try:
        cls = resolve_environment(env.name, stored=stored)
    except UnknownEnvironmentError as exc:
        raise JobError(f"{source}: environment.name: {exc}") from None
    # a module:Class can name anything importable: say so in one line when it is no class an
    # environment can be built from, before calling it
    not_one = f"{source}: environment.name: {env.name!r} is not an environment class"
    if not inspect.isclass(cls):
        raise JobError(f"{not_one} (it is a {type(cls).__name__})")
    try:
        params = inspect.signature(cls).parameters.values()
    except (TypeError, ValueError):
        raise JobError(f"{not_one} (its constructor has no signature to check)") from None
    known = [p.name for p in params if p.kind is inspect.Parameter.KEYWORD_ONLY]
    open_ended = any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params)
    unknown = [] if open_ended else sorted(set(env.options) - set(known))
    if unknown:
        raise JobError(
            f"{source}: environment.{unknown[0]}: unknown option for {env.name!r} "
            f"(known: {', '.join(known)})"
        )
    if not stored and ":" in env.name:
        # named by the caller: its workers, recordings and figures may import it too
        allow_module(env.name.partition(":")[0])
    try:
        environment = make_environment(env.name, env.options)
    except (TypeError, ValueError) as exc:
        raise JobError(f"{source}: {exc}") from None
    missing = [
        name for name in ("spec", "initial_params", "evaluate") if not hasattr(environment, name)
    ]
    if missing or not isinstance(environment.spec, EnvironmentSpec):
        lacks = ", ".join(missing) or "spec (an EnvironmentSpec)"
        raise JobError(f"{not_one}: it has no {lacks} (taxons.envs.environment.Environment)")
    if job.method == "ns" and environment.spec.bounds is None:
        raise JobError(
            f"{source}: method: 'ns' searches on the ground-truth position, which "
            f"{env.name!r} does not give (set environment.position)"
        )
    return environment


def validate(
    job: Job,
    source: str,
    *,
    workers: int | None = None,
    address: str | None = None,
    stored: bool = False,
) -> Environment:
    """Everything checked before a run writes anything: the environment and its options, the
    backend, and the memory the run will need.

    Args:
        job: the job, with its overrides.
        source: names the job in messages (its file, or the store it is read from).
        workers: the evaluator processes asked for (None: the default).
        address: the Ray address asked for on the command line, if any.
        stored: the job was read from a store or a digest (see :func:`check_environment`).

    Returns:
        The job's environment, built in this process.

    Raises:
        RunError: the first problem found (exit code 2).
    """
    try:
        environment = check_environment(job, source, stored=stored)
        if address and job.backend != "ray":
            raise JobError("--address: a Ray cluster's address, only with --backend ray")
        if job.backend == "ray":
            require_ray()
        check_resources(job, environment.spec, source, workers=workers)
    except (JobError, RayMissingError) as exc:
        raise RunError(str(exc)) from None
    return environment

