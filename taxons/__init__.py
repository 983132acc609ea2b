"""taxons: Task Agnostic eXploration of Outcome spaces through Novelty and Surprise.

A repertoire of diverse controllers built from what a camera sees (Paolo et al., ICRA 2020).

The subpackages are the layers of ``docs/architecture.md``, each importing only from those
below it: ``util`` (process plumbing), ``envs`` (the simulators and their registry), ``core``
(the algorithm and its parts, no disk), ``io`` (the store, checkpoints, recordings, figures),
``run`` (evaluator pools, the run session, campaigns), ``tools`` (reports, verification,
reading a repertoire) and ``cli``.
"""

__version__ = "0.2.0"
