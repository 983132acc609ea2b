"""What a run keeps on disk: the store (``archive.h5``), the checkpoints, the rerun
recordings and the figures. Imports ``taxons.core`` and below.
"""
