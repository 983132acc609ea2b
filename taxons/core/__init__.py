"""The algorithm and its parts, with no disk and no processes: the job file, the search
(Algorithm 1, ask/tell), the methods, novelty, the autoencoder, coverage and the records a
generation hands to its keeper. Imports only ``taxons.envs`` and ``taxons.util``.
"""

from taxons.util.exports import lazy_exports

_EXPORTS = {
    "Job": "taxons.core.job",
    "JobError": "taxons.core.job",
    "load_job": "taxons.core.job",
    "parse_job": "taxons.core.job",
    "Search": "taxons.core.search",
    "SearchState": "taxons.core.search",
    "METHODS": "taxons.core.methods",
    "Autoencoder": "taxons.core.autoencoder",
    "GenerationRecord": "taxons.core.records",
    "GenerationHistory": "taxons.core.records",
    "Checkpoint": "taxons.core.records",
}
__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
