from dataclasses import replace

import numpy as np
import pytest

from taxons.core.autoencoder import Autoencoder
from taxons.core.job import parse_job
from taxons.core.methods import NOVELTY, SURPRISE
from taxons.core.search import (
    Search,
    SearchState,
    most_novel,
    mutate,
    next_worst,
    novelty,
    select,
)
from taxons.envs.maze import HardMaze
from taxons.run.pool import InProcessPool
from tests.conftest import make_run, run_generations


def test_mutation_statistics():
    rng = np.random.default_rng(0)
    params = np.zeros((2000, 50), np.float32)
    out = mutate(params, rng, rate=0.2, sigma=0.05, limit=5.0)
    changed = out != 0
    assert out.dtype == np.float32 and out.shape == params.shape
    assert changed.mean() == pytest.approx(0.2, abs=0.005)
    assert out[changed].std() == pytest.approx(0.05, rel=0.02)
    assert abs(out[changed].mean()) < 0.002
    assert not np.shares_memory(out, params) and (params == 0).all()


def test_mutation_clips_to_the_limit():
    params = np.full((100, 10), 4.99, np.float32)
    out = mutate(params, np.random.default_rng(1), rate=1.0, sigma=1.0, limit=5.0)
    assert out.max() <= 5.0 and out.min() >= -5.0 and (out == 5.0).any()


def test_mutation_is_reproducible():
    params = np.random.default_rng(0).normal(size=(10, 5)).astype(np.float32)
    a = mutate(params, np.random.default_rng(7), rate=0.2, sigma=0.05, limit=5.0)
    b = mutate(params, np.random.default_rng(7), rate=0.2, sigma=0.05, limit=5.0)
    assert np.array_equal(a, b)


def test_select_best_and_worst():
    scores = np.array([0.5, 3.0, 1.0, 3.0, -1.0, 2.0])
    best, worst = select(scores, 2)
    assert best.tolist() == [1, 3]  # tie broken by index
    assert sorted(worst.tolist()) == [0, 4]
    assert not set(best) & set(worst)


SMALL_JOB = """
name = "unit"
seed = 3
generations = 6
[search]
population = 12
archive_per_generation = 3
[autoencoder]
train_interval = 2
epochs = 1
batch_size = 8
[environment]
name = "maze"
steps = 50
"""


@pytest.fixture
def small_search(tmp_path):
    job = parse_job(SMALL_JOB)
    env = HardMaze(**job.environment.options)
    run = make_run(job, env, tmp_path / "run")
    yield run, InProcessPool(env)
    run.close()


def step(run, pool):
    """One more generation of ``run``, stored and checkpointed."""
    run.execute(pool, generations=run.state.generation + 1)


def test_generation_archives_q_best_and_replaces_q_worst(small_search, monkeypatch):
    run, pool = small_search
    seen = {}
    original = pool.evaluate

    def spy(params):
        seen["params"] = params.copy()
        return original(params)

    monkeypatch.setattr(pool, "evaluate", spy)
    step(run, pool)
    search = run.state
    evaluated = seen["params"]
    outcome = original(evaluated)
    latents, _ = search.autoencoder.describe(outcome.frames)
    scores = novelty(latents, latents, 15)  # empty archive: reference is the population
    best, worst = select(scores, 3)
    assert np.array_equal(search.archive.params[: len(best)], evaluated[best])
    assert np.array_equal(search.population[worst], evaluated[best])
    keep = np.setdiff1d(np.arange(12), worst)
    assert np.array_equal(search.population[keep], evaluated[keep])
    assert run.store.file["history/metric"][0] == NOVELTY


def archive_parents_job(r):
    """SMALL_JOB with ``search.archive_parents = r``."""
    q = "archive_per_generation = 3"
    return parse_job(SMALL_JOB.replace(q, f"{q}\narchive_parents = {r}"))


def test_most_novel_picks_the_archives_sparsest_rows_first():
    rng = np.random.default_rng(0)
    cluster = rng.normal(0.0, 0.01, size=(20, 3))
    rows = np.concatenate([cluster[:7], [[5.0, 0, 0]], cluster[7:], [[-2.0, 0, 0]]])
    assert most_novel(rows, 2, 5).tolist() == [7, 21]
    assert sorted(most_novel(rows[:3], 5, 5).tolist()) == [0, 1, 2]  # fewer rows than asked
    assert next_worst(np.array([5.0, 1.0, 4.0, 0.0, 3.0, 2.0]), 2, 2).tolist() == [4, 5]


def test_archive_parents_replace_the_next_worst_with_the_archives_most_novel(tmp_path, monkeypatch):
    job = archive_parents_job(2)
    env = HardMaze(**job.environment.options)
    seen = []
    original = Search._select

    def spy(self, outcome, latents, scores):
        before = self.state.population.copy()
        best = original(self, outcome, latents, scores)
        archived = self.state.archive.params.copy()
        seen.append(
            (before, self.state.population.copy(), scores, self.state.archive.latents, archived)
        )
        return best

    monkeypatch.setattr(Search, "_select", spy)
    run_generations(job, env, tmp_path / "run", 6).close()
    assert len(seen) == 6
    moved = 0
    for before, after, scores, latents, archived in seen:
        order = np.argsort(-scores, kind="stable")
        expected = before.copy()
        expected[order[-3:]] = before[order[:3]]
        picks = np.argsort(-novelty(latents, latents, 15), kind="stable")[:2]
        expected[order[-5:-3]] = archived[picks]
        assert np.array_equal(after, expected)
        moved += not np.array_equal(archived[picks], before[order[-5:-3]])
    assert moved == 6  # the archive's picks are not the policies already in those slots


def test_archive_parents_resume_exactly_and_zero_is_the_papers_loop(tmp_path):
    from taxons.run.pool import InProcessPool
    from taxons.run.session import resume_run

    job = archive_parents_job(2)
    env = HardMaze(**job.environment.options)

    def archive(run):
        return run.state.archive.params.copy(), run.state.population.copy()

    straight = run_generations(job, env, tmp_path / "straight", 6)
    want = archive(straight)
    straight.close()
    run_generations(job, env, tmp_path / "split", 3).close()
    with resume_run(tmp_path / "split") as run:
        run.execute(InProcessPool(env), generations=6)
        got = archive(run)
    assert all(np.array_equal(a, b) for a, b in zip(want, got, strict=True))
    paper = run_generations(parse_job(SMALL_JOB), env, tmp_path / "paper", 6)
    explicit = run_generations(archive_parents_job(0), env, tmp_path / "zero", 6)
    assert all(np.array_equal(a, b) for a, b in zip(archive(paper), archive(explicit), strict=True))
    assert not np.array_equal(archive(paper)[0], want[0])  # the option changes the search
    paper.close()
    explicit.close()


def test_latents_always_match_the_current_autoencoder(small_search):
    run, pool = small_search
    search = run.state
    for _ in range(6):
        step(run, pool)
        codes = search.autoencoder.encode(search.archive.frames)
        np.testing.assert_allclose(search.archive.latents, codes, rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(
            run.store.file["archive/latents"][()], codes, rtol=1e-6, atol=1e-6
        )
    assert search.autoencoder.trainings == 3
    history = run.store.history()
    assert np.isnan(history["ae_loss"]).tolist() == [True, False] * 3


@pytest.mark.slow
@pytest.mark.parametrize("training_set", ["buffer", "buffer+archive", "archive"])
def test_training_set_is_the_buffer_the_archive_or_both(tmp_path, training_set):
    option = f'training_set = "{training_set}"'
    job = parse_job(SMALL_JOB.replace("epochs = 1", f"epochs = 1\n{option}"))
    env = HardMaze(**job.environment.options)
    with make_run(job, env, tmp_path / "run") as run:
        store, search, pool = run.store, run.state, InProcessPool(env)
        trained_on = []
        original = search.autoencoder.train

        def spy(frames, **kwargs):
            trained_on.append(frames.copy())
            return original(frames, **kwargs)

        search.autoencoder.train = spy
        for _ in range(4):
            step(run, pool)
            if search.last_training == search.generation - 1:
                buffer = store.buffer(range(search.generation - 2, search.generation))
                archive = search.archive.frames  # the frames just archived included
                expected = {
                    "buffer": [buffer],
                    "buffer+archive": [buffer, archive],
                    "archive": [archive],
                }[training_set]
                assert np.array_equal(trained_on[-1], np.concatenate(expected))
        assert len(trained_on) == 2


@pytest.mark.slow
def test_training_frames_draws_a_fixed_number_from_the_training_set(tmp_path):
    text = SMALL_JOB.replace(
        "epochs = 1", 'epochs = 1\ntraining_set = "archive"\ntraining_frames = 50'
    )
    job = parse_job(text)
    env = HardMaze(**job.environment.options)
    with make_run(job, env, tmp_path / "run") as run:
        search = run.state
        trained_on = []
        original = search.autoencoder.train
        search.autoencoder.train = lambda frames, **kw: (
            trained_on.append(frames.copy()) or original(frames, **kw)
        )
        run.execute(InProcessPool(env), generations=2)
        (frames,) = trained_on
        archive = search.archive.frames  # 6 frames, each drawn about 8 times
        assert len(frames) == 50
        assert all((archive == f).all(axis=(1, 2, 3)).any() for f in frames)
        assert len({f.tobytes() for f in frames}) == len({f.tobytes() for f in archive})


def test_surprise_is_reconstruction_error():
    ae = Autoencoder(seed=0)
    frames = np.random.default_rng(0).integers(0, 256, (5, 64, 64, 3), dtype=np.uint8)
    latents, surprise = ae.describe(frames)
    import torch

    x = torch.from_numpy(frames).permute(0, 3, 1, 2).float() / 255
    with torch.no_grad():
        y = ae.net(x)
        z = ae.net.encode(x)
    np.testing.assert_allclose(surprise, ((y - x) ** 2).mean(dim=(1, 2, 3)).numpy(), rtol=1e-5)
    np.testing.assert_allclose(latents, z.numpy(), rtol=1e-5, atol=1e-6)


@pytest.mark.slow
def test_surprise_is_only_used_after_the_first_training(tmp_path):
    text = SMALL_JOB.replace("train_interval = 2", "train_interval = 3")
    job = parse_job(text).with_overrides(generations=24)
    env = HardMaze(**job.environment.options)
    with run_generations(job, env, tmp_path / "run", 24) as run:
        metric = run.store.history()["metric"]
    assert (metric[:3] == NOVELTY).all()
    later = metric[3:]
    assert (later == SURPRISE).sum() >= 5 and (later == NOVELTY).sum() >= 5


def test_the_surprise_is_computed_only_where_it_selects_and_nothing_else_changes():
    job = parse_job(SMALL_JOB).with_overrides(generations=10)
    env = HardMaze(**job.environment.options)
    runs = []
    for always in (False, True):
        state = SearchState.fresh(job, env.spec, env.initial_params)
        search = Search.from_job(
            job,
            spec=env.spec,
            state=state,
            evaluate=env.evaluate,
            initial_params=env.initial_params,
            always_surprise=always,
        )
        runs.append((state, [search.step() for _ in range(10)]))
    (lazy, lazy_steps), (full, full_steps) = runs
    for name in ("params", "frames", "positions"):
        assert np.array_equal(getattr(lazy.archive, name), getattr(full.archive, name)), name
    assert np.array_equal(lazy.archive.latents, full.archive.latents)
    metrics = []
    for (record, report), (full_record, full_report) in zip(lazy_steps, full_steps, strict=True):
        assert np.array_equal(record.score, full_record.score) and record.metric == report.metric
        assert full_report.surprise is not None
        if report.metric == SURPRISE:
            assert np.array_equal(report.surprise, full_report.surprise)
        else:
            assert report.surprise is None
        metrics.append(report.metric)
    assert SURPRISE in metrics and NOVELTY in metrics[2:]


def test_ask_and_tell_with_an_evaluator_of_ones_own_is_step_to_the_bit():
    job = parse_job(SMALL_JOB).with_overrides(generations=8)
    env = HardMaze(**job.environment.options)
    states = [SearchState.fresh(job, env.spec, env.initial_params) for _ in range(2)]
    stepped = Search.from_job(
        job,
        spec=env.spec,
        state=states[0],
        evaluate=env.evaluate,
        initial_params=env.initial_params,
    )
    driven = Search.from_job(job, spec=env.spec, state=states[1], initial_params=env.initial_params)
    for _ in range(8):
        record, _ = stepped.step()
        population = driven.ask()
        told, _ = driven.tell(env.evaluate(population.copy()))
        assert np.array_equal(record.params, told.params) and record.metric == told.metric
        assert record.history.generation == told.history.generation
    assert states[0].autoencoder.trainings == states[1].autoencoder.trainings >= 1
    for name in ("params", "frames", "positions", "latents"):
        assert np.array_equal(getattr(states[0].archive, name), getattr(states[1].archive, name))


@pytest.mark.parametrize("descriptor", ["raw", "clipped"])
def test_ns_descriptor_is_the_position_raw_or_clipped_into_the_bounds(descriptor):
    job = parse_job(
        SMALL_JOB.replace(
            "population = 12", f"population = 12\nposition_descriptor = '{descriptor}'"
        )
    )
    job = job.with_overrides(method="ns", generations=4)
    env = HardMaze(**job.environment.options)

    def far(params):  # outcomes that end up to 600 units outside the maze, as a fallen cube
        outcome = env.evaluate(params)
        return replace(outcome, positions=(outcome.positions * 3 - 600).astype(np.float32))

    state = SearchState.fresh(job, env.spec, env.initial_params)
    search = Search.from_job(
        job, spec=env.spec, state=state, evaluate=far, initial_params=env.initial_params
    )
    for _ in range(4):
        search.step()
    positions = state.archive.positions
    (x0, x1), (y0, y1) = env.spec.bounds
    outside = (
        (positions[:, 0] < x0)
        | (positions[:, 0] > x1)
        | (positions[:, 1] < y0)
        | (positions[:, 1] > y1)
    )
    assert outside.any()  # the archive keeps the outcomes as they ended
    expected = (
        positions
        if descriptor == "raw"
        else np.clip(positions, env.spec.bounds[:, 0], env.spec.bounds[:, 1])
    )
    assert np.array_equal(state.archive.latents, expected.astype(np.float32))


def test_ask_and_tell_must_alternate():
    job = parse_job(SMALL_JOB)
    env = HardMaze(**job.environment.options)
    state = SearchState.fresh(job, env.spec, env.initial_params)
    search = Search.from_job(job, spec=env.spec, state=state, initial_params=env.initial_params)
    with pytest.raises(RuntimeError, match="without ask"):
        search.tell(env.evaluate(state.population))
    with pytest.raises(RuntimeError, match="use ask"):
        search.step()
    before = state.evaluations
    population = search.ask()
    with pytest.raises(RuntimeError, match="again before tell"):
        search.ask()
    outcome = env.evaluate(population)
    short = type(outcome)(frames=outcome.frames[:-1], positions=outcome.positions[:-1])
    with pytest.raises(ValueError, match="for a population of"):
        search.tell(short)
    search.tell(outcome)  # the refused outcomes left the generation open
    assert state.generation == 1 and state.evaluations == before + len(population)


def test_the_readmes_ask_and_tell_example_runs(monkeypatch, capsys):
    from tests.conftest import ROOT

    blocks = (ROOT / "README.md").read_text().split("```python\n")
    example = next(b.split("```")[0] for b in blocks if "search.ask()" in b)
    monkeypatch.chdir(ROOT)
    exec(compile(example, "README.md", "exec"), {})
    size, coverage = capsys.readouterr().out.split()
    assert int(size) > 0 and float(coverage) > 0


def test_a_search_is_composed_of_the_parts_it_is_given():
    from taxons.core.methods import METHODS
    from taxons.core.search import autoencoder_trainer

    job = parse_job(SMALL_JOB).with_overrides(generations=4)
    env = HardMaze(**job.environment.options)
    state = SearchState.fresh(job, env.spec, env.initial_params)
    start = state.population.copy()
    trained = []

    def trainer(st):
        trained.append(st.generation)
        return autoencoder_trainer(job.autoencoder)(st)

    parts = dict(
        config=job.search,
        method=METHODS["taxons"],
        train_interval=2,
        grid=job.coverage.grid,
        spec=env.spec,
        state=state,
        variation=lambda population, rngs: population,  # no variation at all
    )
    search = Search(**parts, trainer=trainer, evaluate=env.evaluate)
    search.step()
    # the population asked for is the one given (less the Q worst, replaced by the best)
    assert len(search.archive) == job.search.archive_per_generation
    assert all(any(np.array_equal(p, q) for q in start) for p in search.archive.params)
    search.step()
    assert trained == [1]  # the trainer it was given, every train_interval generations
    with pytest.raises(ValueError, match="give the search a trainer"):
        Search(**parts, trainer=None)
