"""What a run keeps on disk: the store (``archive.h5``), the checkpoints, the rerun
recordings and the figures. Imports ``taxons.core`` and below.
"""

from taxons.util.exports import lazy_exports

_EXPORTS = {
    "Store": "taxons.io.store",
    "StoreError": "taxons.io.store",
    "StoreSchema": "taxons.io.store",
    "stores_under": "taxons.io.store",
    "Recorder": "taxons.io.recording",
}
__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
