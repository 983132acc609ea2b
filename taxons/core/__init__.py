"""The algorithm and its parts, with no disk and no processes: the job file, the search
(Algorithm 1, ask/tell), the methods, novelty, the autoencoder, coverage and the records a
generation hands to its keeper. Imports only ``taxons.envs`` and ``taxons.util``.
"""
