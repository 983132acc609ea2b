"""The TAXONS search loop (Algorithm 1 of Paolo et al., 2020), from plain parts.

One generation, read top to bottom in :meth:`Search.step`:

1. **mutate** every policy of the population (each parameter, with probability ``p_d``, gets
   N(0, sigma) noise; parameters stay within the environment's limit);
2. **evaluate** them in the environment (the evaluator pool) into final frames and positions;
3. **describe** each frame with the autoencoder: the outcome descriptor is its encoder code,
   its surprise the reconstruction error; the frames go to the training buffer;
4. **score**: novelty is the mean distance to the k nearest descriptors among the archive and
   the current population (itself excluded); a fair coin picks novelty or surprise as this
   generation's metric;
5. **select**: the Q best by that metric enter the archive (the repertoire) and replace the Q
   worst in the population;
6. every I generations the autoencoder trains J epochs on the buffer, the buffer is emptied and
   every archived frame is re-encoded, so archived descriptors always match the autoencoder.

Before the first training the autoencoder is random and its reconstruction error says nothing
about how often an outcome was seen, so selection uses novelty only (as the paper's code did);
the coin is still drawn so that the random streams do not depend on the training schedule.

The job's ``method`` picks one of the paper's eight variants of this loop (the TAXONS
ablations and the baselines, :mod:`taxons.methods`): what the descriptor in step 4 is, which
metric selects, whether step 6 happens, and whether step 1 mutates or draws new policies.

Random state is explicit: a :class:`numpy.random.SeedSequence` from the job's seed spawns one
generator per purpose (initial population, mutation, metric choice, training order, network
initialisation, and the random descriptors, scores and policies of ``rns`` and ``rs``).
Nothing random happens in the workers, so results do not depend on how many there are.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from taxons.autoencoder import Autoencoder
from taxons.checkpoint import (
    CHECKPOINT_DIR,
    Checkpoint,
    fault_point,
    remove_stale_autoencoders,
    save_autoencoder,
    save_checkpoint,
)
from taxons.coverage import coverage
from taxons.environment import EnvironmentSpec, Outcome
from taxons.job import Job
from taxons.methods import METHODS, RANDOM_DESCRIPTOR_DIM, descriptor_dim
from taxons.novelty import NoveltyIndex, novelty
from taxons.store import METRIC_NAMES, GenerationRecord, Store

__all__ = [
    "NOVELTY",
    "RANDOM",
    "SURPRISE",
    "Search",
    "mutate",
    "novelty",
    "select",
]

NOVELTY, SURPRISE, RANDOM = (METRIC_NAMES.index(n) for n in ("novelty", "surprise", "random"))

Evaluator = Callable[[np.ndarray], Outcome]


def mutate(
    params: np.ndarray, rng: np.random.Generator, *, rate: float, sigma: float, limit: float
) -> np.ndarray:
    """A mutated copy of ``params``: each entry, with probability ``rate``, gets N(0, sigma)
    noise; the result is clipped to [-limit, limit]."""
    mask = rng.random(params.shape) < rate
    noise = rng.normal(0.0, sigma, size=params.shape)
    out = params.astype(np.float64) + np.where(mask, noise, 0.0)
    return np.clip(out, -limit, limit).astype(np.float32)


def select(scores: np.ndarray, q: int) -> tuple[np.ndarray, np.ndarray]:
    """Indices of the ``q`` best (highest) and ``q`` worst scores; ties go to the lower index."""
    order = np.argsort(-np.asarray(scores), kind="stable")
    return order[:q], order[len(order) - q :]


def _autoencoder(job: Job, *, seed: int) -> Autoencoder:
    a = job.autoencoder
    return Autoencoder(
        seed=seed,
        latent_dim=a.latent_dim,
        learning_rate=a.learning_rate,
        batch_size=a.batch_size,
        precision=a.precision,
        device=a.device,
        code_activation=a.code_activation,
        batch_norm=a.batch_norm,
        output_bias=a.output_bias,
    )


@dataclass
class Archive:
    """The repertoire in memory (the store holds the same rows on disk)."""

    params: list[np.ndarray] = field(default_factory=list)
    frames: list[np.ndarray] = field(default_factory=list)
    positions: list[np.ndarray] = field(default_factory=list)
    latents: np.ndarray | None = None

    def __len__(self) -> int:
        return sum(len(p) for p in self.params)

    def all_frames(self) -> np.ndarray:
        return np.concatenate(self.frames) if self.frames else np.zeros((0, 64, 64, 3), np.uint8)

    def all_positions(self) -> np.ndarray:
        return np.concatenate(self.positions) if self.positions else np.zeros((0, 2), np.float32)


@dataclass(frozen=True)
class GenerationReport:
    """What :meth:`Search.step` returns, for progress display."""

    generation: int
    metric: int
    archive_size: int
    evaluations: int
    coverage: float
    ae_loss: float
    seconds: float
    #: the generation's population: its final frames, and its novelty and surprise where the
    #: method computes them (None otherwise); for display, not copied
    frames: np.ndarray | None = None
    novelty: np.ndarray | None = None
    surprise: np.ndarray | None = None


class Search:
    """One TAXONS run: the population, the archive, the autoencoder and the random streams.

    Args:
        job: the validated job.
        spec: the environment's static facts.
        evaluate: maps a (M, P) float32 population to its :class:`Outcome` (usually
            :meth:`taxons.pool.EvaluatorPool.evaluate`).
        store: where each generation is written.
        initial_params: a callable drawing the initial population from a generator (the
            environment's ``initial_params``).
        faults: returns the evaluator's fault count so far (for the history).

    Every generation ends with a checkpoint (every ``job.checkpoint_interval``), and
    :meth:`resume` continues from one exactly: the random streams, the autoencoder and its
    optimiser, the buffer and the archive are restored, not recomputed.
    """

    def __init__(
        self,
        *,
        job: Job,
        spec: EnvironmentSpec,
        evaluate: Evaluator,
        store: Store,
        initial_params: Callable[[np.random.Generator, int], np.ndarray],
        faults: Callable[[], int] = lambda: 0,
    ):
        self.job = job
        self.spec = spec
        self.evaluate = evaluate
        self.store = store
        self.faults = faults
        self.method = METHODS[job.method]
        self.initial_params = initial_params
        # spawned children depend only on their index, so a stream added at the end leaves
        # every earlier stream (and every earlier run) unchanged
        seeds = np.random.SeedSequence(job.seed).spawn(6)
        init_rng, mutation_seed, metric_seed, training_seed, torch_seed, random_seed = seeds
        self.rngs = {
            "mutation": np.random.default_rng(mutation_seed),
            "metric": np.random.default_rng(metric_seed),
            "training": np.random.default_rng(training_seed),
            "random": np.random.default_rng(random_seed),
        }
        self.autoencoder = _autoencoder(job, seed=int(torch_seed.generate_state(1)[0]))
        self.population = initial_params(np.random.default_rng(init_rng), job.search.population)
        width = descriptor_dim(
            job.method, latent_dim=job.autoencoder.latent_dim, param_count=spec.param_count
        )
        self.archive = Archive(latents=np.zeros((0, width), np.float32))
        # the archive's k-d tree, kept between generations (rebuilt after a re-encoding)
        self.novelty_index = NoveltyIndex(k=job.search.novelty_k)
        self.buffer: list[np.ndarray] = []
        self.generation = 0
        self.evaluations = 0
        self.last_training = -1
        self.checkpointed = 0
        self.elapsed_before = 0.0
        self.started = time.perf_counter()
        self.checkpoint_dir = store.path / CHECKPOINT_DIR
        self.autoencoder_file = save_autoencoder(
            self.checkpoint_dir, 0, self.autoencoder.state_dict()
        )
        self.checkpoint()  # generation 0: a run killed before its first generation resumes

    @classmethod
    def resume(
        cls,
        *,
        job: Job,
        spec: EnvironmentSpec,
        evaluate: Evaluator,
        store: Store,
        checkpoint: Checkpoint,
        autoencoder_state: dict,
        initial_params: Callable[[np.random.Generator, int], np.ndarray] | None = None,
        faults: Callable[[], int] = lambda: 0,
    ) -> Search:
        """A search continuing from ``checkpoint``, exactly as if it had never stopped.

        ``store`` must have been reopened at the checkpoint (:meth:`Store.reopen`).
        ``initial_params`` is needed by ``rs``, which draws new policies every generation.
        """
        self = cls.__new__(cls)
        self.method = METHODS[job.method]
        self.initial_params = initial_params
        self.job, self.spec, self.evaluate, self.store, self.faults = (
            job,
            spec,
            evaluate,
            store,
            faults,
        )
        self.rngs = {}
        for name, state in checkpoint.rng.items():
            rng = np.random.default_rng()
            rng.bit_generator.state = state
            self.rngs[name] = rng
        if "random" not in self.rngs:  # a checkpoint of a taxons run before rns and rs existed
            self.rngs["random"] = np.random.default_rng(
                np.random.SeedSequence(job.seed).spawn(6)[5]
            )
        self.autoencoder = _autoencoder(job, seed=0)
        self.autoencoder.load_state_dict(autoencoder_state)
        self.population = checkpoint.population.copy()
        rows = store.archive()
        q = job.search.archive_per_generation
        self.archive = Archive(
            params=[rows["params"][i : i + q] for i in range(0, len(rows["params"]), q)],
            frames=[rows["frames"][i : i + q] for i in range(0, len(rows["frames"]), q)],
            positions=[rows["positions"][i : i + q] for i in range(0, len(rows["positions"]), q)],
            latents=checkpoint.latents.copy(),
        )
        self.novelty_index = NoveltyIndex(k=job.search.novelty_k)
        self.generation = checkpoint.generation
        self.evaluations = checkpoint.evaluations
        self.last_training = checkpoint.last_training
        buffered = store.buffer(range(checkpoint.last_training + 1, checkpoint.generation))
        m = job.search.population
        self.buffer = [buffered[i : i + m] for i in range(0, len(buffered), m)]
        self.checkpointed = checkpoint.generation
        self.elapsed_before = checkpoint.elapsed
        self.started = time.perf_counter()
        self.checkpoint_dir = store.path / CHECKPOINT_DIR
        self.autoencoder_file = checkpoint.autoencoder_file
        return self

    def elapsed(self) -> float:
        """Seconds of search so far, over every session of this run."""
        return self.elapsed_before + time.perf_counter() - self.started

    def checkpoint(self) -> None:
        """Writes the checkpoint of the generations done so far (see ``taxons.checkpoint``)."""
        fault_point("checkpoint", self.generation - 1)
        save_checkpoint(
            self.checkpoint_dir,
            Checkpoint(
                generation=self.generation,
                evaluations=self.evaluations,
                elapsed=self.elapsed(),
                archive_size=len(self.archive),
                population=self.population,
                latents=self.archive.latents,
                rng={name: rng.bit_generator.state for name, rng in self.rngs.items()},
                trainings=self.autoencoder.trainings,
                last_training=self.last_training,
                autoencoder_file=self.autoencoder_file,
                faults=self.faults(),
            ),
        )
        remove_stale_autoencoders(self.checkpoint_dir, keep=self.autoencoder_file)
        self.checkpointed = self.generation

    def step(self) -> GenerationReport:
        """Runs one generation and writes it to the store."""
        s, a, method = self.job.search, self.job.autoencoder, self.method
        t0 = time.perf_counter()
        if method.random_policies:
            self.population = self.initial_params(self.rngs["random"], s.population)
        else:
            self.population = mutate(
                self.population,
                self.rngs["mutation"],
                rate=s.mutation_rate,
                sigma=s.mutation_sigma,
                limit=self.spec.param_limit,
            )
        faults_before = self.faults()
        outcome = self.evaluate(self.population)
        self.evaluations += len(self.population)
        t1 = time.perf_counter()

        surprise = None
        if method.uses_autoencoder:
            latents, surprise = self.autoencoder.describe(outcome.frames)
        elif method.descriptor == "position":
            latents = outcome.positions.astype(np.float32)
        elif method.descriptor == "params":
            latents = self.population.copy()
        elif method.descriptor == "random":
            latents = self.rngs["random"].random((s.population, RANDOM_DESCRIPTOR_DIM))
            latents = latents.astype(np.float32)
        else:
            latents = np.full((s.population, 1), np.nan, np.float32)
        if method.trains:
            self.buffer.append(outcome.frames)
        t2 = time.perf_counter()

        novelty_scores = None
        if method.metric == "random":
            metric, scores = RANDOM, self.rngs["random"].random(s.population)
        else:
            if method.metric == "mixed":
                coin = self.rngs["metric"].random() < 0.5
                # a random network's reconstruction error says nothing of how often an
                # outcome was seen: novelty only until the first training
                metric = SURPRISE if coin and self.autoencoder.trainings > 0 else NOVELTY
            else:
                metric = SURPRISE if method.metric == "surprise" else NOVELTY
            # novelty is computed in surprise generations too: the recordings show both
            novelty_scores = self.novelty_index.novelty(latents, self.archive.latents)
            scores = surprise if metric == SURPRISE else novelty_scores
        best, worst = select(scores, s.archive_per_generation)
        self.archive.params.append(self.population[best].copy())
        self.archive.frames.append(outcome.frames[best])
        self.archive.positions.append(outcome.positions[best])
        self.archive.latents = np.concatenate([self.archive.latents, latents[best]])
        self.population[worst] = self.population[best]
        t3 = time.perf_counter()

        loss = float("nan")
        retrained = method.trains and (self.generation + 1) % a.train_interval == 0
        if retrained:
            # the buffer is the population's last I generations, bunched where it is now;
            # the archive is spread over every place the search has been (docs/results.md)
            training_frames = np.concatenate(
                {
                    "buffer": self.buffer,
                    "buffer+archive": self.buffer + self.archive.frames,
                    "archive": self.archive.frames,
                }[a.training_set]
            )
            if a.training_frames:
                # a fixed size whatever the set's: the cost of a training stays the paper's
                # (M x I frames), and a small archive is seen as often as a full buffer
                draw = self.rngs["training"].integers(0, len(training_frames), a.training_frames)
                training_frames = training_frames[np.sort(draw)]
            report = self.autoencoder.train(
                training_frames, epochs=a.epochs, rng=self.rngs["training"]
            )
            loss = report.epoch_losses[-1]
            self.buffer.clear()
            self.last_training = self.generation
            self.archive.latents = self.autoencoder.encode(self.archive.all_frames())
            self.novelty_index.invalidate()
            # a new name, written before the checkpoint that points at it
            self.autoencoder_file = save_autoencoder(
                self.checkpoint_dir, self.autoencoder.trainings, self.autoencoder.state_dict()
            )
        t4 = time.perf_counter()

        q = len(best)
        cov = coverage(self.archive.all_positions(), self.spec.bounds, self.job.coverage.grid)
        record = GenerationRecord(
            params=self.archive.params[-1],
            frames=self.archive.frames[-1],
            latents=self.archive.latents[-q:],
            positions=self.archive.positions[-1],
            score=scores[best].astype(np.float32),
            metric=metric,
            relabelled=self.archive.latents[:-q] if retrained else None,
            buffer_frames=outcome.frames,
            history={
                "generation": self.generation,
                "coverage": cov,
                "archive_size": len(self.archive),
                "metric": metric,
                "evaluations": self.evaluations,
                "ae_loss": loss,
                "wall_time": self.elapsed_before + t4 - self.started,
                "faults": self.faults() - faults_before,
                "time_evaluate": t1 - t0,
                "time_autoencoder": (t2 - t1) + (t4 - t3),
                "time_novelty": t3 - t2,
            },
        )
        self.generation += 1
        due = self.generation % self.job.checkpoint_interval == 0
        self.store.append(record, checkpoint=self.checkpoint if due else None)
        return GenerationReport(
            generation=self.generation - 1,
            metric=metric,
            archive_size=len(self.archive),
            evaluations=self.evaluations,
            coverage=cov,
            ae_loss=loss,
            seconds=time.perf_counter() - t0,
            frames=outcome.frames,
            novelty=novelty_scores,
            surprise=surprise,
        )

    def run(
        self,
        generations: int,
        on_generation: Callable[[GenerationReport], None] | None = None,
        should_stop: Callable[[], bool] = lambda: False,
    ) -> bool:
        """Runs generations until ``generations`` are done in total or ``should_stop()`` says
        so between two generations; the last generation is always checkpointed.

        Returns:
            True when all ``generations`` are done.
        """
        while self.generation < generations and not should_stop():
            report = self.step()
            if on_generation is not None:
                on_generation(report)
        if self.checkpointed < self.generation:
            self.checkpoint()
        return self.generation >= generations
