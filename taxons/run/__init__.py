"""Running searches: the evaluator pools (local processes, Ray), the run session
(``start_run`` / ``resume_run`` / ``Run.execute``), the resource checks and campaigns. Imports
``taxons.io`` and below.

The run session's names are handed on from here (``from taxons.run import start_run``), as
when ``taxons.run`` was its module.
"""

from taxons.util.exports import lazy_exports

_EXPORTS = {
    "Run": "taxons.run.session",
    "RunComplete": "taxons.run.session",
    "RunError": "taxons.run.session",
    "SessionEnd": "taxons.run.session",
    "StopRequest": "taxons.run.session",
    "make_pool": "taxons.run.session",
    "run_session": "taxons.run.session",
    "check_environment": "taxons.run.session",
    "resume_run": "taxons.run.session",
    "start_run": "taxons.run.session",
    "store_schema": "taxons.run.session",
    "validate": "taxons.run.session",
    "EvaluatorPool": "taxons.run.pool",
    "InProcessPool": "taxons.run.pool",
    "PoolError": "taxons.run.pool",
    "load_campaign": "taxons.run.campaign",
    "run_campaign": "taxons.run.scheduler",
}
__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
