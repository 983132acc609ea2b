"""The flat module names of taxons 0.1 (``taxons.maze``, ``taxons.store``, ...), kept for
users' scripts and job files for one release.

Importing an old name gives the module at its new place (the same module object, so a patch
or an ``isinstance`` check through either name sees the same thing) and warns with a
``DeprecationWarning`` that names the new place. ``taxons.run``, once the run session's
module, is now the package that holds it and still hands on the session's names.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.machinery
import sys
import warnings

__all__ = ["MOVED", "install"]

MOVED = {
    "taxons._fds": "taxons.util.fds",
    "taxons.faults": "taxons.util.faults",
    "taxons.provenance": "taxons.util.provenance",
    "taxons.environment": "taxons.envs.environment",
    "taxons.maze": "taxons.envs.maze",
    "taxons.ant": "taxons.envs.ant",
    "taxons.kuka": "taxons.envs.kuka",
    "taxons.gym": "taxons.envs.gym",
    "taxons.coverage": "taxons.core.coverage",
    "taxons.novelty": "taxons.core.novelty",
    "taxons.autoencoder": "taxons.core.autoencoder",
    "taxons.methods": "taxons.core.methods",
    "taxons.records": "taxons.core.records",
    "taxons.outcome_space": "taxons.core.outcome_space",
    "taxons.job": "taxons.core.job",
    "taxons.search": "taxons.core.search",
    "taxons.store": "taxons.io.store",
    "taxons.checkpoint": "taxons.io.checkpoint",
    "taxons.recording": "taxons.io.recording",
    "taxons.figures": "taxons.io.figures",
    "taxons.pool": "taxons.run.pool",
    "taxons.ray_pool": "taxons.run.ray_pool",
    "taxons.resources": "taxons.run.resources",
    "taxons.campaign": "taxons.run.campaign",
    "taxons.ray_campaign": "taxons.run.ray_campaign",
    "taxons.report": "taxons.tools.report",
    "taxons.verify": "taxons.tools.verify",
    "taxons.repertoire": "taxons.tools.repertoire",
    "taxons.reproduce": "taxons.tools.reproduce",
}


class _MovedFinder(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    def find_spec(self, fullname, path=None, target=None):
        if fullname not in MOVED:
            return None
        return importlib.machinery.ModuleSpec(fullname, self)

    def create_module(self, spec):
        new = MOVED[spec.name]
        warnings.warn(
            f"{spec.name} has moved to {new}; the old name goes in the next release",
            DeprecationWarning,
            stacklevel=2,
        )
        return importlib.import_module(new)

    def exec_module(self, module):
        pass  # the module at its new place is already executed


def install() -> None:
    """Puts the finder of the old names first on ``sys.meta_path`` (once): first, so that no
    stale file of an old name (an older checkout on the path, an editable install's map)
    is found instead."""
    if not any(isinstance(f, _MovedFinder) for f in sys.meta_path):
        sys.meta_path.insert(0, _MovedFinder())
