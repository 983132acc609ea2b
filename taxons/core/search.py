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
   worst in the population (with ``search.archive_parents`` R, a departure from the paper,
   the R next worst are then replaced by the archive's R most novel policies);
6. every I generations the autoencoder trains J epochs on its training set (``autoencoder.
   training_set``: the archive's frames by default, the paper's buffer of the last I
   generations' frames, or both), the buffer is emptied and every archived frame is re-encoded,
   so archived descriptors always match the autoencoder.

Before the first training the autoencoder is random and its reconstruction error says nothing
about how often an outcome was seen, so selection uses novelty only (as the paper's code did);
the coin is still drawn so that the random streams do not depend on the training schedule.

The job's ``method`` picks one of the paper's eight variants of this loop (the TAXONS
ablations and the baselines, :mod:`taxons.core.methods`): what the descriptor in step 4 is, which
metric selects, whether step 6 happens, and whether step 1 mutates or draws new policies.

Random state is explicit: a :class:`numpy.random.SeedSequence` from the job's seed spawns one
generator per purpose (initial population, mutation, metric choice, training order, network
initialisation, and the random descriptors, scores and policies of ``rns`` and ``rs``).
Nothing random happens in the workers, so results do not depend on how many there are.

A generation is :meth:`Search.ask` (step 1: the population to evaluate) and
:meth:`Search.tell` (steps 3-6, given the population's outcome), so a script can evaluate with
an evaluator of its own; :meth:`Search.step` is the two around the search's own evaluator.

The search is composed of its parts: the variation of step 1 (:func:`mutation`, or
:func:`redraw` for ``rs``), the method's descriptor and metric (steps 3-4), the archive
(:class:`~taxons.core.records.Archive`, in the state) and the trainer of step 6
(:func:`autoencoder_trainer`), each given to :class:`Search` with the config sections it reads
(:meth:`Search.from_job` builds them from a job). It writes nothing and advances its state in
place: :meth:`Search.step` returns what the generation produced (a
:class:`~taxons.core.records.GenerationRecord` and a
:class:`~taxons.core.records.GenerationReport`) and writes nothing.
Its state is one :class:`SearchState`, built fresh (:meth:`SearchState.fresh`) or from a
checkpoint (:meth:`SearchState.restored`), and mirrored into a checkpoint by
:meth:`SearchState.to_checkpoint`. The store, the checkpoint files and the order they are
written in belong to :mod:`taxons.run.session`.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from taxons.core.autoencoder import Autoencoder, TrainingReport
from taxons.core.config import AutoencoderConfig, SearchConfig
from taxons.core.coverage import coverage
from taxons.core.job import Job
from taxons.core.methods import METHODS, RANDOM, SURPRISE, Method, descriptor_dim, training_due
from taxons.core.novelty import NoveltyIndex, novelty
from taxons.core.records import (
    Archive,
    Checkpoint,
    GenerationHistory,
    GenerationRecord,
    GenerationReport,
    autoencoder_file,
)
from taxons.envs.environment import EnvironmentSpec, Outcome

__all__ = [
    "Search",
    "Trainer",
    "Variation",
    "autoencoder_trainer",
    "mutation",
    "redraw",
    "SearchState",
    "make_autoencoder",
    "most_novel",
    "mutate",
    "next_worst",
    "novelty",
    "ranking",
    "select",
]

Evaluator = Callable[[np.ndarray], Outcome]

#: The generators a search draws from, spawned in this order from the job's seed (the
#: initial population's and the network's are used once, at the start). Spawned children
#: depend only on their index, so a stream added at the end leaves every earlier stream (and
#: every earlier run) unchanged.
STREAMS = ("init", "mutation", "metric", "training", "torch", "random")


def mutate(
    params: np.ndarray, rng: np.random.Generator, *, rate: float, sigma: float, limit: float
) -> np.ndarray:
    """A mutated copy of ``params``: each entry, with probability ``rate``, gets N(0, sigma)
    noise; the result is clipped to [-limit, limit]."""
    mask = rng.random(params.shape) < rate
    noise = rng.normal(0.0, sigma, size=params.shape)
    out = params.astype(np.float64) + np.where(mask, noise, 0.0)
    return np.clip(out, -limit, limit).astype(np.float32)


def ranking(scores: np.ndarray) -> np.ndarray:
    """Indices of ``scores`` from the highest to the lowest; ties go to the lower index."""
    return np.argsort(-np.asarray(scores), kind="stable")


def select(scores: np.ndarray, q: int) -> tuple[np.ndarray, np.ndarray]:
    """Indices of the ``q`` best (highest) and ``q`` worst scores; ties go to the lower index."""
    order = ranking(scores)
    return order[:q], order[len(order) - q :]


def next_worst(scores: np.ndarray, q: int, r: int) -> np.ndarray:
    """Indices of the ``r`` worst scores after the ``q`` worst (the order of :func:`select`)."""
    order = ranking(scores)
    return order[len(order) - q - r : len(order) - q]


def most_novel(descriptors: np.ndarray, r: int, k: int) -> np.ndarray:
    """Indices of the ``r`` rows of ``descriptors`` most novel among the rows themselves (k
    nearest, itself excluded), most novel first; ties go to the lower index. All rows, most
    novel first, where there are fewer than ``r``."""
    return ranking(novelty(descriptors, descriptors, k))[:r]


def make_autoencoder(job: Job, *, seed: int = 0) -> Autoencoder:
    """The job's autoencoder, its weights drawn from ``seed`` (load a state over them to
    restore one)."""
    return Autoencoder.from_config(job.autoencoder, seed=seed)


@dataclass
class SearchState:
    """Everything that carries a search from one generation to the next.

    Both ways of building one (:meth:`fresh`, :meth:`restored`) and its mirror
    (:meth:`to_checkpoint`) name every field: the dataclass has no defaults, so a field
    added here and forgotten on one path fails at once rather than drifting.

    Attributes:
        generation: generations done.
        evaluations: episodes run so far.
        elapsed: seconds of search in the sessions before this one.
        population: float32 (M, P), the population the next generation mutates.
        archive: the repertoire, with every archived latent code.
        rngs: the generators still drawn from (mutation, metric, training, random).
        autoencoder: the network, with its optimiser and its count of trainings.
        buffer: the final frames of each generation since the last training (methods that
            train), oldest first.
        last_training: generation index of the last training, -1 before the first.
        faults: worker faults so far (the pool's count, restored with the run).
    """

    generation: int
    evaluations: int
    elapsed: float
    population: np.ndarray
    archive: Archive
    rngs: dict[str, np.random.Generator]
    autoencoder: Autoencoder
    buffer: list[np.ndarray]
    last_training: int
    faults: int

    @classmethod
    def fresh(
        cls,
        job: Job,
        spec: EnvironmentSpec,
        initial_params: Callable[[np.random.Generator, int], np.ndarray],
    ) -> SearchState:
        """The state before the first generation, drawn from the job's seed."""
        seeds = dict(
            zip(STREAMS, np.random.SeedSequence(job.seed).spawn(len(STREAMS)), strict=True)
        )
        width = descriptor_dim(
            job.method, latent_dim=job.autoencoder.latent_dim, param_count=spec.param_count
        )
        return cls(
            generation=0,
            evaluations=0,
            elapsed=0.0,
            population=initial_params(np.random.default_rng(seeds["init"]), job.search.population),
            archive=Archive(descriptor_dim=width),
            rngs={
                name: np.random.default_rng(seeds[name])
                for name in ("mutation", "metric", "training", "random")
            },
            autoencoder=make_autoencoder(job, seed=int(seeds["torch"].generate_state(1)[0])),
            buffer=[],
            last_training=-1,
            faults=0,
        )

    @classmethod
    def restored(
        cls,
        job: Job,
        checkpoint: Checkpoint,
        *,
        autoencoder_state: dict,
        archive_rows: dict[str, np.ndarray],
        buffered: np.ndarray,
    ) -> SearchState:
        """The state a checkpoint describes, exactly as it was.

        Args:
            job: the run's job.
            checkpoint: the run's last checkpoint.
            autoencoder_state: the state in the checkpoint's autoencoder file.
            archive_rows: the store's archive, cut back to the checkpoint
                (:meth:`taxons.io.store.Store.archive` after :meth:`~taxons.io.store.Store.reopen`).
            buffered: the store's buffered frames of the generations since the last training
                (:meth:`taxons.io.store.Store.buffer`).
        """
        rngs = {}
        for name, state in checkpoint.rng.items():
            rng = np.random.default_rng()
            rng.bit_generator.state = state
            rngs[name] = rng
        if "random" not in rngs:  # a checkpoint of a taxons run before rns and rs existed
            seeds = np.random.SeedSequence(job.seed).spawn(len(STREAMS))
            rngs["random"] = np.random.default_rng(seeds[STREAMS.index("random")])
        autoencoder = make_autoencoder(job)
        autoencoder.load_state_dict(autoencoder_state)
        m = job.search.population

        def per_generation(values: np.ndarray, size: int) -> list[np.ndarray]:
            return [values[i : i + size] for i in range(0, len(values), size)]

        return cls(
            generation=checkpoint.generation,
            evaluations=checkpoint.evaluations,
            elapsed=checkpoint.elapsed,
            population=checkpoint.population.copy(),
            archive=Archive.of(
                params=archive_rows["params"],
                frames=archive_rows["frames"],
                positions=archive_rows["positions"],
                latents=checkpoint.latents,
            ),
            rngs=rngs,
            autoencoder=autoencoder,
            buffer=per_generation(buffered, m),
            last_training=checkpoint.last_training,
            faults=checkpoint.faults,
        )

    @property
    def autoencoder_file(self) -> str:
        """The checkpoint directory's file for the autoencoder as it is now."""
        return autoencoder_file(self.autoencoder.trainings)

    def to_checkpoint(self, *, elapsed: float, faults: int) -> Checkpoint:
        """The checkpoint of this state (``elapsed``: seconds of search over every session;
        ``faults``: the pool's count now)."""
        return Checkpoint(
            generation=self.generation,
            evaluations=self.evaluations,
            elapsed=elapsed,
            archive_size=len(self.archive),
            population=self.population,
            latents=self.archive.latents,
            rng={name: rng.bit_generator.state for name, rng in self.rngs.items()},
            trainings=self.autoencoder.trainings,
            last_training=self.last_training,
            autoencoder_file=self.autoencoder_file,
            faults=faults,
        )


#: ``vary(population, rngs)`` -> the population to evaluate (step 1): the last one mutated, or
#: (``rs``) a new draw from the prior; ``rngs`` are the search's generators by name
Variation = Callable[[np.ndarray, dict], np.ndarray]
#: ``train(state)`` -> the training's report (step 6): the autoencoder trained on the training
#: set, the buffer emptied, the archive re-encoded
Trainer = Callable[["SearchState"], TrainingReport]


def mutation(config: SearchConfig, *, limit: float) -> Variation:
    """The paper's variation: every parameter, with probability ``p_d``, gets N(0, sigma)
    noise, kept within ``limit``; from the ``mutation`` stream."""

    def vary(population: np.ndarray, rngs: dict) -> np.ndarray:
        return mutate(
            population,
            rngs["mutation"],
            rate=config.mutation_rate,
            sigma=config.mutation_sigma,
            limit=limit,
        )

    return vary


def redraw(
    initial_params: Callable[[np.random.Generator, int], np.ndarray], size: int
) -> Variation:
    """``rs``'s variation: a new population from the prior every generation, from the
    ``random`` stream."""
    return lambda population, rngs: initial_params(rngs["random"], size)


def autoencoder_trainer(config: AutoencoderConfig) -> Trainer:
    """The training step of the autoencoder methods: ``config.epochs`` epochs on the training
    set (``config.training_set``: the archive's frames, the buffer's, or both; a draw of
    ``config.training_frames`` of them where it is set), then the buffer emptied and every
    archived frame re-encoded (so archived descriptors always match the network, the one kept
    when the divergence guard undid the training)."""

    def train(st: SearchState) -> TrainingReport:
        # the buffer is the population's last I generations, bunched where it is now;
        # the archive is spread over every place the search has been (docs/notebook/README.md)
        frames = np.concatenate(
            {
                "buffer": st.buffer,
                "buffer+archive": [*st.buffer, st.archive.frames],
                "archive": [st.archive.frames],
            }[config.training_set]
        )
        if config.training_frames:
            # a fixed size whatever the set's: the cost of a training stays the paper's
            # (M x I frames), and a small archive is seen as often as a full buffer
            draw = st.rngs["training"].integers(0, len(frames), config.training_frames)
            frames = frames[np.sort(draw)]
        report = st.autoencoder.train(frames, epochs=config.epochs, rng=st.rngs["training"])
        st.buffer.clear()
        st.last_training = st.generation
        st.archive.relabel(st.autoencoder.encode(st.archive.frames))
        return report

    return train


class Search:
    """One TAXONS run: Algorithm 1 over a :class:`SearchState`, composed of its parts.

    Args:
        config: the loop's keys (M, Q, k, the variation's rates, ``archive_parents``,
            ``position_descriptor``).
        method: what describes an outcome and picks the metric (:mod:`taxons.core.methods`),
            and whether the autoencoder trains.
        train_interval: I, generations between two trainings (for the methods that train).
        grid: the coverage grid's cells per side.
        spec: the environment's static facts.
        state: where the search starts (:meth:`SearchState.fresh` or
            :meth:`SearchState.restored`); the search advances it in place, with its archive
            (:class:`~taxons.core.records.Archive`) and its autoencoder.
        variation: step 1 (:func:`mutation`, or :func:`redraw` for ``rs``).
        trainer: step 6 (:func:`autoencoder_trainer`); None for a method that never trains.
        evaluate: maps a (M, P) float32 population to its :class:`Outcome` (usually
            :meth:`taxons.run.pool.EvaluatorPool.evaluate`), for :meth:`step`; None for a search
            driven by :meth:`ask` and :meth:`tell` alone.
        faults: returns the evaluator's fault count so far (for the history).
        always_surprise: compute the population's surprise in every generation, not only in
            those that select by it (the decoder is a third of describing a population). The
            archive and the store are the same either way; only the report's ``surprise``
            (shown in the recordings) is ``None`` in the other generations.

    :meth:`from_job` builds one from a job's sections, the parts its method uses.
    """

    def __init__(
        self,
        *,
        config: SearchConfig,
        method: Method,
        train_interval: int,
        grid: int,
        spec: EnvironmentSpec,
        state: SearchState,
        variation: Variation,
        trainer: Trainer | None,
        evaluate: Evaluator | None = None,
        faults: Callable[[], int] = lambda: 0,
        always_surprise: bool = False,
    ):
        if method.trains and trainer is None:
            raise ValueError(f"{method.name} trains its autoencoder: give the search a trainer")
        self.config = config
        self.method = method
        self.train_interval = train_interval
        self.grid = grid
        self.spec = spec
        self.state = state
        self.variation = variation
        self.trainer = trainer
        self.evaluate = evaluate
        self.faults = faults
        self.always_surprise = always_surprise
        # the archive's k-d tree, kept between generations (rebuilt after a re-encoding)
        self.novelty_index = NoveltyIndex(k=config.novelty_k)
        self.elapsed_before = state.elapsed
        self.started = time.perf_counter()
        # (start time, evaluator faults) of the generation asked for and not yet told
        self._asked: tuple[float, int] | None = None

    @classmethod
    def from_job(
        cls,
        job: Job,
        *,
        spec: EnvironmentSpec,
        state: SearchState,
        initial_params: Callable[[np.random.Generator, int], np.ndarray],
        **kwargs,
    ) -> Search:
        """The search a job describes: its ``[search]``, the autoencoder's schedule and
        training, the coverage grid, and its method's variation and trainer; ``kwargs`` are
        :class:`Search`'s ``evaluate``, ``faults`` and ``always_surprise``."""
        method = METHODS[job.method]
        variation = (
            redraw(initial_params, job.search.population)
            if method.random_policies
            else mutation(job.search, limit=spec.param_limit)
        )
        return cls(
            config=job.search,
            method=method,
            train_interval=job.autoencoder.train_interval,
            grid=job.coverage.grid,
            spec=spec,
            state=state,
            variation=variation,
            trainer=autoencoder_trainer(job.autoencoder) if method.trains else None,
            **kwargs,
        )

    # the state's parts most readers want
    archive = property(lambda self: self.state.archive)
    autoencoder = property(lambda self: self.state.autoencoder)
    population = property(lambda self: self.state.population)
    generation = property(lambda self: self.state.generation)
    evaluations = property(lambda self: self.state.evaluations)
    last_training = property(lambda self: self.state.last_training)

    def elapsed(self) -> float:
        """Seconds of search so far, over every session of this run."""
        return self.elapsed_before + time.perf_counter() - self.started

    def checkpoint(self) -> Checkpoint:
        """The checkpoint of the generations done so far."""
        return self.state.to_checkpoint(elapsed=self.elapsed(), faults=self.faults())

    def step(self) -> tuple[GenerationRecord, GenerationReport]:
        """Runs one generation with the search's own evaluator: :meth:`ask`, evaluate,
        :meth:`tell`. Returns what the store keeps of it and what is shown."""
        if self.evaluate is None:
            raise RuntimeError("step() needs the search's evaluate; use ask() and tell()")
        return self.tell(self.evaluate(self.ask()))

    def ask(self) -> np.ndarray:
        """The generation's population to evaluate, (M, P) float32: the last one mutated (or,
        for ``rs``, a new draw from the prior). Each ``ask`` must be followed by one
        :meth:`tell` with its outcome before the next ``ask``.

        Raises:
            RuntimeError: the previous population was asked for and not told.
        """
        if self._asked is not None:
            raise RuntimeError("ask() again before tell(): evaluate the population asked for")
        st = self.state
        t0 = time.perf_counter()
        st.population = self.variation(st.population, st.rngs)  # 1. mutate (rs: redraw)
        self._asked = (t0, self.faults())
        return st.population

    def tell(self, outcome: Outcome) -> tuple[GenerationRecord, GenerationReport]:
        """Completes the generation :meth:`ask` began, with its population's ``outcome`` (from
        any evaluator: frames and positions in population order): :meth:`describe`, score,
        select into the archive, and :meth:`train` when the generation is a training one
        (:meth:`training_due`).

        Returns:
            What the store keeps of the generation, and what is shown of it.

        Raises:
            RuntimeError: nothing was asked for.
            ValueError: the outcome is not one per policy asked for.
        """
        if self._asked is None:
            raise RuntimeError("tell() without ask(): there is no population to tell about")
        st = self.state
        if len(outcome.frames) != len(st.population) or len(outcome.positions) != len(
            st.population
        ):
            raise ValueError(
                f"the outcome has {len(outcome.frames)} frames and {len(outcome.positions)} "
                f"positions for a population of {len(st.population)}"
            )
        (t0, faults_before), self._asked = self._asked, None
        # 2. the population was evaluated between ask and tell
        st.evaluations += len(st.population)
        t1 = time.perf_counter()
        metric, latents, surprise = self.describe(outcome)  # 3.
        t2 = time.perf_counter()
        scores, novelty_scores = self._score(metric, latents, surprise)  # 4.
        best = self._select(outcome, latents, scores)  # 5.
        t3 = time.perf_counter()
        # 6. every I generations, train and re-encode the archive
        retrained = self.training_due()
        training = self.train() if retrained else None
        loss = training.epoch_losses[-1] if training is not None else float("nan")
        t4 = time.perf_counter()

        cov = coverage(st.archive.positions, self.spec.bounds, self.grid)
        history = GenerationHistory(
            generation=st.generation,
            coverage=cov,
            archive_size=len(st.archive),
            metric=metric,
            evaluations=st.evaluations,
            ae_loss=loss,
            wall_time=self.elapsed_before + t4 - self.started,
            faults=self.faults() - faults_before,
            time_evaluate=t1 - t0,
            time_autoencoder=(t2 - t1) + (t4 - t3),
            time_novelty=t3 - t2,
        )
        record = self._record(outcome, scores, best, metric, history, retrained=retrained)
        st.generation += 1
        report = GenerationReport(
            generation=st.generation - 1,
            metric=metric,
            archive_size=len(st.archive),
            evaluations=st.evaluations,
            coverage=cov,
            ae_loss=loss,
            ae_undone=training is not None and training.undone,
            seconds=time.perf_counter() - t0,
            frames=outcome.frames,
            novelty=novelty_scores,
            surprise=surprise,
        )
        return record, report

    def _record(
        self,
        outcome: Outcome,
        scores: np.ndarray,
        best: np.ndarray,
        metric: int,
        history: GenerationHistory,
        *,
        retrained: bool,
    ) -> GenerationRecord:
        """What the store keeps of the generation: the rows just archived, their scores, the
        population's frames for the buffer, the archive's new codes after a training."""
        archive, q = self.state.archive, len(best)
        return GenerationRecord(
            params=archive.params[-q:],
            frames=archive.frames[-q:],
            latents=archive.latents[-q:],
            positions=archive.positions[-q:],
            score=scores[best].astype(np.float32),
            metric=metric,
            relabelled=archive.latents[:-q] if retrained else None,
            buffer_frames=outcome.frames,
            history=history,
        )

    def describe(self, outcome: Outcome) -> tuple[int, np.ndarray, np.ndarray | None]:
        """Step 3: the generation's metric, and the population's outcome descriptors and
        surprise (None where no one reads it); the frames join the training buffer. With
        ``search.position_descriptor = "clipped"`` a position descriptor (``ns``) is the final
        (x, y) clipped into the environment's bounds; the archive keeps the positions as
        simulated, so coverage and goal reaching see the same outcomes either way.

        The metric is drawn first (from its own stream) so that the surprise is computed only
        in the generations that select by it."""
        st, method = self.state, self.method
        metric = method.choose_metric(st.rngs["metric"], st.autoencoder.trainings)
        bounds = self.spec.bounds
        if self.config.position_descriptor == "clipped" and bounds is not None:
            # only the descriptor is clipped: the archive keeps the simulated positions
            clipped = np.clip(outcome.positions, bounds[:, 0], bounds[:, 1])
            outcome = replace(outcome, positions=clipped.astype(np.float32))
        latents, surprise = method.describe(
            outcome,
            st.population,
            st.autoencoder,
            st.rngs["random"],
            metric == SURPRISE or self.always_surprise,
        )
        if method.trains:
            st.buffer.append(outcome.frames)
        return metric, latents, surprise

    def _score(
        self, metric: int, latents: np.ndarray, surprise: np.ndarray | None
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """Step 4: the scores that select, and the novelty (None in random generations)."""
        if metric == RANDOM:
            return self.state.rngs["random"].random(self.config.population), None
        # novelty is computed in surprise generations too: the recordings show both
        novelty_scores = self.novelty_index.novelty(latents, self.state.archive.latents)
        return (surprise if metric == SURPRISE else novelty_scores), novelty_scores

    def _select(self, outcome: Outcome, latents: np.ndarray, scores: np.ndarray) -> np.ndarray:
        """Step 5: the Q best enter the archive and replace the Q worst; returns the best. With
        ``search.archive_parents`` R, the R next worst are then replaced by the archive's R
        most novel policies (novelty among the archive's descriptors alone, the ones just
        archived included), which brings parents back to where the population has left: a
        function of the archive, so it draws nothing and needs nothing more in a checkpoint."""
        st, s = self.state, self.config
        q = s.archive_per_generation
        best, worst = select(scores, q)
        st.archive.append(
            params=st.population[best],
            frames=outcome.frames[best],
            positions=outcome.positions[best],
            latents=latents[best],
        )
        st.population[worst] = st.population[best]
        if s.archive_parents:
            picks = most_novel(st.archive.latents, s.archive_parents, s.novelty_k)
            slots = next_worst(scores, q, len(picks))
            st.population[slots] = st.archive.params[picks]
        return best

    def training_due(self) -> bool:
        """Whether the generation being told ends a training interval (every I generations,
        for the methods that train)."""
        return training_due(
            self.state.generation,
            interval=self.train_interval,
            trains=self.method.trains,
        )

    def train(self) -> TrainingReport:
        """Step 6, the training step (the search's trainer: :func:`autoencoder_trainer`);
        returns the training's report. :meth:`tell` calls it when :meth:`training_due`."""
        report = self.trainer(self.state)
        self.novelty_index.invalidate()
        return report
