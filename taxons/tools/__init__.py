"""Reading finished runs: reports and their statistics, verification, a repertoire read from
a script (replay, export, goal reaching) and reproducing committed results. Imports
``taxons.run`` and below.
"""

from taxons.util.exports import lazy_exports

_EXPORTS = {
    "Repertoire": "taxons.tools.repertoire",
    "verify_store": "taxons.tools.verify",
    "find_stores": "taxons.tools.report",
}
__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
