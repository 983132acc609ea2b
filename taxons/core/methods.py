"""The paper's eight search methods (Section IV), as the three choices that tell them apart.

Every method shares the search loop of :mod:`taxons.core.search` (mutate, evaluate, describe,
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

Each :class:`Method` carries the first two as functions (``describe`` and ``choose_metric``),
so the search loop calls them and never branches on a method's name. Every random draw they
make comes from the generator the loop hands them, in a fixed order, so that a method's runs
stay reproducible.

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

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from taxons.core.autoencoder import Autoencoder
    from taxons.envs.environment import Outcome

__all__ = [
    "METHODS",
    "METRIC_NAMES",
    "NOVELTY",
    "RANDOM",
    "RANDOM_DESCRIPTOR_DIM",
    "SURPRISE",
    "Method",
    "descriptor_dim",
    "training_due",
]

#: The selection metrics, in the order of their codes in the store (``archive/metric``,
#: ``history/metric``).
METRIC_NAMES = ("novelty", "surprise", "random")
NOVELTY, SURPRISE, RANDOM = range(len(METRIC_NAMES))

#: Dimension of ``rns``'s random descriptors (the paper's 10-D space).
RANDOM_DESCRIPTOR_DIM = 10

#: ``describe(outcome, params, autoencoder, rng, surprise)`` -> (descriptors float32 (M, D),
#: surprise (M,) or None): the outcome descriptors of one evaluated population, and its
#: surprise where ``surprise`` asks for it and the descriptor has one (None otherwise).
Describe = Callable[
    ["Outcome", np.ndarray, "Autoencoder", np.random.Generator, bool],
    tuple[np.ndarray, np.ndarray | None],
]
#: ``choose_metric(rng, trainings)`` -> the generation's metric (:data:`NOVELTY`, ...).
ChooseMetric = Callable[[np.random.Generator, int], int]


def _by_autoencoder(outcome, params, autoencoder, rng, surprise):
    # the encoder alone gives the same codes to the bit (Autoencoder.encode): the decoder,
    # a third of describing, runs only where its reconstruction error is read
    if surprise:
        return autoencoder.describe(outcome.frames)
    return autoencoder.encode(outcome.frames), None


def _by_position(outcome, params, autoencoder, rng, surprise):
    return outcome.positions.astype(np.float32), None


def _by_params(outcome, params, autoencoder, rng, surprise):
    return params.copy(), None


def _at_random(outcome, params, autoencoder, rng, surprise):
    return rng.random((len(params), RANDOM_DESCRIPTOR_DIM)).astype(np.float32), None


def _none(outcome, params, autoencoder, rng, surprise):
    return np.full((len(params), 1), np.nan, np.float32), None


def _mixed(rng: np.random.Generator, trainings: int) -> int:
    # a random network's reconstruction error says nothing of how often an outcome was seen:
    # novelty only until the first training; the coin is drawn all the same, so that the
    # metric stream does not depend on the training schedule
    coin = rng.random() < 0.5
    return SURPRISE if coin and trainings > 0 else NOVELTY


def _always(metric: int) -> ChooseMetric:
    return lambda rng, trainings: metric


_DESCRIBE: dict[str, Describe] = {
    "autoencoder": _by_autoencoder,
    "position": _by_position,
    "params": _by_params,
    "random": _at_random,
    "none": _none,
}
_CHOOSE: dict[str, ChooseMetric] = {
    "mixed": _mixed,
    "novelty": _always(NOVELTY),
    "surprise": _always(SURPRISE),
    "random": _always(RANDOM),
}


@dataclass(frozen=True)
class Method:
    """What defines one search method.

    Attributes:
        name: the job file's ``method``.
        descriptor: ``"autoencoder"``, ``"position"``, ``"params"``, ``"random"`` or ``"none"``.
        metric: ``"mixed"``, ``"novelty"``, ``"surprise"`` or ``"random"``.
        trains: the autoencoder is trained every ``train_interval`` generations.
        random_policies: the population is drawn afresh from the prior every generation.

    The descriptor and the metric name the behaviour that :attr:`describe` and
    :attr:`choose_metric` carry out. ``describe`` draws from the generator it is given only
    for ``random`` descriptors; ``choose_metric`` draws one number a generation for ``mixed``
    and none otherwise. A ``random`` metric scores with the loop's random stream instead of
    novelty.
    """

    name: str
    descriptor: str
    metric: str
    trains: bool = False
    random_policies: bool = False

    @property
    def uses_autoencoder(self) -> bool:
        return self.descriptor == "autoencoder"

    @property
    def describe(self) -> Describe:
        return _DESCRIBE[self.descriptor]

    @property
    def choose_metric(self) -> ChooseMetric:
        return _CHOOSE[self.metric]

    def __post_init__(self) -> None:
        if self.descriptor not in _DESCRIBE or self.metric not in _CHOOSE:
            raise ValueError(f"method {self.name!r}: unknown descriptor or metric")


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


def training_due(generation: int, *, interval: int, trains: bool) -> bool:
    """Whether generation ``generation`` (0-based) ends in a training: every ``interval``
    generations (``autoencoder.train_interval``), for a method that ``trains``. The search, its
    time to go and the CLI's stop note all read the schedule here."""
    return trains and (generation + 1) % interval == 0
