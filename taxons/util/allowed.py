"""The modules a user allowed taxons to import for a ``module:Class`` environment.

Importing a module runs its code, so a name read from a store or a run digest (stored data,
perhaps from someone else) is imported only where the user named that module: in a job file
they passed on the command line, or with ``taxons --allow-module MODULE``. The allowance is
kept in an environment variable, so that the processes a run starts (its evaluator workers,
a campaign's runs) inherit it.
"""

from __future__ import annotations

import os

__all__ = ["ALLOW_MODULES_VARIABLE", "allow_module", "allowed_modules"]

ALLOW_MODULES_VARIABLE = "TAXONS_ALLOW_MODULES"


def allow_module(module: str) -> None:
    """Allows ``module`` in this process and those it starts."""
    allowed = allowed_modules()
    if module and module not in allowed:
        os.environ[ALLOW_MODULES_VARIABLE] = ",".join([*allowed, module])


def allowed_modules() -> list[str]:
    """The modules allowed so far."""
    return [m for m in os.environ.get(ALLOW_MODULES_VARIABLE, "").split(",") if m]
