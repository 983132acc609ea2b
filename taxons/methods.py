"""The paper's eight search methods (Section IV), as the three choices that tell them apart.

Every method shares the search loop of :mod:`taxons.search` (mutate, evaluate, describe,
score, select Q=5 into the archive, replace the Q worst) so that their curves compare at equal
archive sizes. They differ in:

- the **outcome descriptor** each policy gets: the autoencoder's code of its final frame
  (``autoencoder``), the ground-truth final (x, y) (``position``), its own parameter vector
  (``params``), a fresh uniform draw in [0, 1]^10 per evaluation (``random``), or none
  (``none``: stored as NaN);
- the **selection metric**: novelty, surprise, the TAXONS mix (a fair coin each generation;
  novelty only until the first training, as the paper's code did), or a random score;
- whether the autoencoder is **trained** (every I generations on the buffer, then every
  archived code is re-encoded), and whether the population is **mutated** or drawn afresh from
  the prior every generation.

===========  ===========  ========  =======  ======================================
method       descriptor   metric    trains   population
===========  ===========  ========  =======  ======================================
``taxons``   autoencoder  mixed     yes      mutated
``taxo-n``   autoencoder  novelty   yes      mutated
``taxo-s``   autoencoder  surprise  yes      mutated (surprise from the start: before
                                             the first training, of the random network)
``nt``       autoencoder  novelty   never    mutated
``ns``       position     novelty   --       mutated
``pns``      params       novelty   --       mutated
``rns``      random       novelty   --       mutated
``rs``       none         random    --       random policies every generation
===========  ===========  ========  =======  ======================================
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["METHODS", "RANDOM_DESCRIPTOR_DIM", "Method", "descriptor_dim"]

#: Dimension of ``rns``'s random descriptors (the paper's 10-D space).
RANDOM_DESCRIPTOR_DIM = 10


@dataclass(frozen=True)
class Method:
    """What defines one search method.

    Attributes:
        name: the job file's ``method``.
        descriptor: ``"autoencoder"``, ``"position"``, ``"params"``, ``"random"`` or ``"none"``.
        metric: ``"mixed"``, ``"novelty"``, ``"surprise"`` or ``"random"``.
        trains: the autoencoder is trained on the buffer every ``train_interval`` generations.
        random_policies: the population is drawn afresh from the prior every generation.
    """

    name: str
    descriptor: str
    metric: str
    trains: bool = False
    random_policies: bool = False

    @property
    def uses_autoencoder(self) -> bool:
        return self.descriptor == "autoencoder"


METHODS: dict[str, Method] = {
    m.name: m
    for m in (
        Method(name="taxons", descriptor="autoencoder", metric="mixed", trains=True),
        Method(name="taxo-n", descriptor="autoencoder", metric="novelty", trains=True),
        Method(name="taxo-s", descriptor="autoencoder", metric="surprise", trains=True),
        Method(name="nt", descriptor="autoencoder", metric="novelty"),
        Method(name="ns", descriptor="position", metric="novelty"),
        Method(name="pns", descriptor="params", metric="novelty"),
        Method(name="rns", descriptor="random", metric="novelty"),
        Method(name="rs", descriptor="none", metric="random", random_policies=True),
    )
}


def descriptor_dim(method: str, *, latent_dim: int, param_count: int) -> int:
    """Width of the stored outcome descriptors of ``method``."""
    return {
        "autoencoder": latent_dim,
        "position": 2,
        "params": param_count,
        "random": RANDOM_DESCRIPTOR_DIM,
        "none": 1,
    }[METHODS[method].descriptor]
