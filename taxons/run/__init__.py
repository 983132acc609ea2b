"""Running searches: the evaluator pools (local processes, Ray), the run session
(``start_run`` / ``resume_run`` / ``Run.execute``), the resource checks and campaigns. Imports
``taxons.io`` and below.
"""
