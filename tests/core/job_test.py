import re
from dataclasses import replace
from pathlib import Path

import pytest

from taxons.core.job import Job, JobError, load_job, parse_job
from tests.conftest import ROOT


def test_paper_job_has_the_paper_settings():
    job = load_job(ROOT / "jobs" / "maze.toml")
    assert (job.generations, job.search.population, job.search.archive_per_generation) == (
        1000,
        100,
        5,
    )
    assert (job.search.novelty_k, job.search.mutation_rate, job.search.mutation_sigma) == (
        15,
        0.2,
        0.05,
    )
    a = job.autoencoder
    assert (a.latent_dim, a.train_interval, a.epochs, a.learning_rate) == (10, 30, 5, 1e-3)
    assert job.environment.name == "maze" and job.environment.options == {"steps": 2000}
    assert job.coverage.grid == 50


def test_defaults_are_maze_toml_and_the_paper_job_differs_in_three_keys():
    defaults = parse_job('name = "x"\n[environment]\nsteps = 2000')
    assert defaults == load_job(ROOT / "jobs" / "maze.toml").with_overrides(name="x")
    # the paper's set-up departs from them in three autoencoder keys (docs/notebook, issue 13)
    paper = load_job(ROOT / "jobs" / "maze-paper.toml").with_overrides(name="x")
    assert (
        replace(
            paper,
            autoencoder=replace(
                paper.autoencoder,
                code_activation="linear",
                training_set="archive",
                input_normalisation="per-pixel",
            ),
        )
        == defaults
    )


def _raw(path: Path) -> dict:
    import tomllib

    return tomllib.loads(path.read_text())


SCREENED = ROOT / "docs" / "notebook" / "jobs" / "screen"  # the notebook's variants
SHIPPED = sorted((ROOT / "jobs").glob("*.toml")) + sorted(SCREENED.glob("*.toml"))


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_key_a_job_file_omits_takes_maze_tomls_value(path):
    """The README's rule: every key is commented in jobs/maze.toml, and a job file that omits
    one gets that value; an omitted environment option gets the environment's own default."""
    import inspect

    from taxons.envs.registry import environment_class

    maze = _raw(ROOT / "jobs" / "maze.toml")
    raw = _raw(path)
    job = load_job(path)
    for key, value in maze.items():
        if isinstance(value, dict) or key == "name" or key in raw:
            continue
        assert getattr(job, key) == value, key
    for table in ("search", "autoencoder", "coverage"):
        for key, value in maze[table].items():
            if key not in raw.get(table, {}):
                assert getattr(getattr(job, table), key) == value, f"{table}.{key}"
    if job.environment.name == maze["environment"]["name"]:
        signature = inspect.signature(environment_class(job.environment.name))
        for key, value in maze["environment"].items():
            if key != "name" and key not in raw.get("environment", {}):
                assert signature.parameters[key].default == value, f"environment.{key}"


def test_round_trip_through_toml():
    job = load_job(ROOT / "jobs" / "maze-smoke.toml")
    assert parse_job(job.to_toml()) == job


@pytest.mark.parametrize(
    "text, key",
    [
        ('name = "x"\ngenerationz = 3', "generationz: unknown key"),
        (
            'name = "x"\n[search]\npopulaton = 3',
            "search.populaton: unknown key (did you mean 'population'?",
        ),
        ('name = "x"\n[autoencoder]\nepochs = "five"', "autoencoder.epochs: expected an integer"),
        ('name = "x"\n[search]\nmutation_rate = true', "search.mutation_rate: expected a number"),
        ('name = "x"\nseed = 1.5', "seed: expected an integer"),
        ('name = "x"\ngenerations = 0', "generations: must be at least 1"),
        ('name = "x"\nbackend = "slurm"', "backend: must be one of 'local', 'ray'"),
        ('name = "x"\nray_address = 6379', "ray_address: expected a string"),
        (
            'name = "x"\n[search]\nmutation_rate = 1.5',
            "search.mutation_rate: must be a probability",
        ),
        (
            'name = "x"\n[search]\npopulation = 10\narchive_per_generation = 6',
            "search.archive_per_generation",
        ),
        (
            'name = "x"\n[search]\npopulation = 10\narchive_per_generation = 3\n'
            "archive_parents = 5",
            "search.archive_parents: must be in [0, population - 2 * archive_per_generation = 4]",
        ),
        (
            'name = "x"\n[search]\narchive_parents = -1',
            "search.archive_parents: must be at least 0",
        ),
        (
            'name = "x"\nmethod = "rs"\n[search]\narchive_parents = 2',
            "search.archive_parents: rs draws a new population every generation",
        ),
        ('name = "x"\n[autoencoder]\nlearning_rate = -1.0', "autoencoder.learning_rate"),
        ('name = "x"\n[autoencoder]\nprecision = "fp8"', "autoencoder.precision"),
        ('name = "x"\n[autoencoder]\ncode_activation = "tanh"', "autoencoder.code_activation"),
        ('name = "x"\n[autoencoder]\nbatch_norm = 1', "autoencoder.batch_norm: expected true"),
        (
            'name = "x"\n[autoencoder]\ntraining_set = "everything"',
            "autoencoder.training_set: must be one of 'buffer'",
        ),
        ('name = "x"\n[autoencoder]\noutput_bias = "zero"', "autoencoder.output_bias: must be"),
        (
            'name = "x"\n[autoencoder]\ninput_normalisation = "global"',
            "autoencoder.input_normalisation: must be one of 'none', 'per-pixel'",
        ),
        (
            'name = "x"\n[autoencoder]\ninput_std_floor = 0',
            "autoencoder.input_std_floor: must be a finite number > 0",
        ),
        ('name = "x"\n[autoencoder]\ntraining_frames = -1', "autoencoder.training_frames"),
        (
            'name = "x"\n[autoencoder]\ndivergence_guard = 0.5',
            "autoencoder.divergence_guard: must be 0 (off) or at least 1",
        ),
        ('name = "x"\n[autoencoder]\ndivergence_guard = -2.0', "autoencoder.divergence_guard"),
        ('name = "x"\nmethod = "taxonz"', "method: unknown method (known: taxons"),
        ('name = "x"\nsearch = 3', "search: expected a table"),
        ('name = "a b"', "name: must be letters"),
        ("seed = 1", "name: missing"),
        ('name = "x"\n[search\n', "not valid TOML"),
    ],
)
def test_bad_values_name_their_key(text, key):
    with pytest.raises(JobError, match=re.escape(key)):
        parse_job(text, "job.toml")


def test_missing_file(tmp_path):
    with pytest.raises(JobError, match="job file not found"):
        load_job(tmp_path / "nope.toml")


def test_overrides_are_validated():
    job = Job(name="x")
    assert job.with_overrides(seed=4, generations=None).seed == 4
    with pytest.raises(JobError, match="generations"):
        job.with_overrides(generations=0)


def test_backend_keys_round_trip():
    job = parse_job('name = "x"\nbackend = "ray"\nray_address = "10.0.0.1:6379"')
    assert (job.backend, job.ray_address) == ("ray", "10.0.0.1:6379")
    assert parse_job(job.to_toml()) == job
    assert parse_job('name = "x"').backend == "local"


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_shipped_job_file_is_valid(path):
    from taxons.run.validation import check_environment

    job = load_job(path)
    if job.environment.name == "gym":
        pytest.importorskip("gymnasium")
    check_environment(job, str(path))


def test_the_paper_job_keeps_the_papers_autoencoder():
    paper = load_job(ROOT / "jobs" / "maze-paper.toml")
    a = paper.autoencoder
    assert a.input_normalisation == "none"
    assert (a.code_activation, a.batch_norm, a.output_bias, a.training_set) == (
        "selu",
        False,
        "default",
        "buffer",
    )
    assert a.training_frames == 0
    assert paper.environment == load_job(ROOT / "jobs" / "maze.toml").environment


def test_the_job_key_reference_is_made_from_the_fields():
    from taxons.core.job import job_keys_markdown

    assert (ROOT / "docs" / "job-keys.md").read_text() == job_keys_markdown(), (
        "regenerate: python -c 'from taxons.core.job import job_keys_markdown; "
        "open(\"docs/job-keys.md\", \"w\").write(job_keys_markdown())'"
    )


def test_every_key_of_the_default_job_has_its_help_and_a_value_at_its_default():
    import tomllib
    from dataclasses import MISSING, fields

    from taxons.core.job import TABLES

    raw = tomllib.loads((ROOT / "jobs" / "maze.toml").read_text())
    for table, cls in TABLES.items():
        written = raw if not table else raw[table]
        documented = {f.name: f for f in fields(cls) if "help" in f.metadata}
        for key, value in written.items():
            if isinstance(value, dict) or (table == "environment" and key != "name"):
                continue  # a table, or an environment's own option
            assert key in documented, f"{table}.{key} has no help on its field"
            f = documented[key]
            if f.default is not MISSING and key not in ("name", "seed"):
                assert value == f.default, f"{table}.{key}: {value!r} against {f.default!r}"


def _bounded_fields():
    from dataclasses import fields

    from taxons.core.job import TABLES

    for table, cls in TABLES.items():
        for f in fields(cls):
            for check in ("min", "above"):
                if check in f.metadata:
                    yield table, f, check


@pytest.mark.parametrize(
    "table, f, check", list(_bounded_fields()), ids=lambda x: getattr(x, "name", str(x))
)
def test_a_value_beyond_a_fields_bound_is_refused_naming_the_key(table, f, check):
    bound = f.metadata[check]
    bad = bound - 1 if check == "min" else bound
    if f.type in ("float", float):
        bad = float(bad) if check == "above" else bound - 0.5
    key = f"{table}.{f.name}" if table else f.name
    text = 'name = "x"\n' + (f"[{table}]\n" if table else "") + f"{f.name} = {bad!r}\n"
    with pytest.raises(JobError, match=f"job: {key}: must be"):
        parse_job(text)
