"""The environment registry: how a job's environment name becomes a class (a registered name
or a ``module:Class`` the user allowed) and an environment built with the job's options."""

from __future__ import annotations

import importlib
import inspect
from typing import Any

from taxons.envs.environment import Environment
from taxons.util.allowed import allowed_modules

__all__ = [
    "UnknownEnvironmentError",
    "environment_class",
    "make_environment",
    "options_with_defaults",
    "register",
    "registered_environments",
    "resolve_environment",
]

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

