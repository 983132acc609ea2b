"""Job specifications: a TOML file, validated completely before anything is written.

A job file has top-level keys ``name``, ``seed``, ``method``, ``generations``,
``checkpoint_interval`` (generations between checkpoints, 1 by default), ``backend`` (where
the evaluations run: ``"local"``, this machine's processes, or ``"ray"``, a Ray cluster),
``ray_address`` (the cluster to join; empty: a Ray instance on this machine) and the tables
``[search]``, ``[autoencoder]``, ``[environment]`` and ``[coverage]``. Every key but ``name``
has a default, the value ``jobs/maze.toml`` gives it (the recommended set-up: the paper's
settings but for the autoencoder's three departures; ``jobs/*-paper.toml`` spell out the
paper's own), and an environment's omitted options take that environment's defaults.
``[environment]`` holds ``name`` and the environment's own options, which the environment
itself validates.

Errors are raised as :class:`JobError` with a message that names the offending key, e.g.
``job.toml: search.population: expected an integer, got 'ten'``.
"""

from __future__ import annotations

import difflib
import tomllib
from dataclasses import MISSING, asdict, dataclass, fields, replace
from pathlib import Path
from typing import Any

import tomli_w

from taxons.core.config import (
    AutoencoderConfig,
    BackendName,
    CoverageConfig,
    EnvironmentConfig,
    InputNormalisation,
    SearchConfig,
    TrainingSet,
    check_options,
    choices,
    field_types,
    option,
    reference_markdown,
)
from taxons.core.methods import METHODS
from taxons.util.allowed import allow_module

__all__ = [
    "BACKENDS",
    "NAME_PATTERN",
    "INPUT_NORMALISATIONS",
    "TRAINING_SETS",
    "AutoencoderConfig",
    "CoverageConfig",
    "EnvironmentConfig",
    "Job",
    "JobError",
    "SearchConfig",
    "job_keys_markdown",
    "load_job",
    "parse_job",
]

#: what a name that becomes a directory or file name may be (a job's, a report comparison's)
NAME_PATTERN = r"[A-Za-z0-9][A-Za-z0-9._-]*"
TRAINING_SETS = choices(TrainingSet)
INPUT_NORMALISATIONS = choices(InputNormalisation)
BACKENDS = choices(BackendName)


class JobError(ValueError):
    """A job file that cannot be used; the message names the file and the key."""


@dataclass(frozen=True)
class Job:
    """A job file: the run's top-level keys and its tables."""

    name: str = option(
        MISSING,
        "names the store (store/<name>) and the run",
        pattern=NAME_PATTERN,
        message="must be letters, digits, '.', '_' or '-' (it names the store)",
    )
    seed: int = option(
        0,
        "seeds every random draw of the run",
        min=0,
        max=2**63 - 1,
        message="must be in [0, 2**63)",
    )
    method: str = option(
        "taxons",
        "one of the eight methods (docs/usage.md)",
        choices=tuple(METHODS),
        message=f"unknown method (known: {', '.join(METHODS)})",
    )
    generations: int = option(1000, "the budget in generations", min=1)
    checkpoint_interval: int = option(
        1, "generations between checkpoints (at most autoencoder.train_interval)", min=1
    )
    backend: BackendName = option(
        "local", "this machine's processes, or a Ray cluster (docs/usage.md)"
    )
    ray_address: str = option(
        "", 'with backend "ray": the cluster (HOST:PORT, "auto"); empty starts Ray here'
    )
    search: SearchConfig = SearchConfig()
    autoencoder: AutoencoderConfig = AutoencoderConfig()
    environment: EnvironmentConfig = EnvironmentConfig()
    coverage: CoverageConfig = CoverageConfig()

    def with_overrides(self, **changes: Any) -> Job:
        """A copy with top-level values replaced (None leaves a value as it is), validated."""
        job = replace(self, **{k: v for k, v in changes.items() if v is not None})
        _check_values(job, "command line")
        return job

    def to_table(self) -> dict[str, Any]:
        """The job as its file's keys: top-level values and one dict a table, the
        environment's options beside its name."""
        data = asdict(self)
        env = data.pop("environment")
        data["environment"] = {"name": env["name"], **env["options"]}
        return data

    def to_toml(self) -> str:
        """The job as TOML text; :func:`parse_job` reads it back to an equal job."""
        return tomli_w.dumps(self.to_table())


#: the job file's tables and the config each becomes ("": the top-level keys)
TABLES = {
    "": Job,
    "search": SearchConfig,
    "autoencoder": AutoencoderConfig,
    "environment": EnvironmentConfig,
    "coverage": CoverageConfig,
}


def job_keys_markdown() -> str:
    """The reference of every job key, from the configs' fields (``docs/job-keys.md``)."""
    head = (
        "# Job keys\n\n"
        "Every key of a job file, from the fields that define it (`taxons/core/config.py`, "
        "`taxons/core/job.py`); a key left out takes its default (`jobs/maze.toml`'s values). "
        "Made by `taxons.core.job.job_keys_markdown()`; `tests/core/job_test.py` keeps this "
        "file equal to it.\n\n"
    )
    return head + reference_markdown(TABLES)


def _type_name(value: Any) -> str:
    return type(value).__name__


def coerce_value(value: Any, kind: Any, where: str) -> Any:
    """``value`` read from TOML as a field of type ``kind`` (a choice is a string, an integer
    is a number); a value of another type is a :class:`JobError` naming ``where``."""
    if choices(kind) is not None:
        kind = str
    if kind is bool:
        if not isinstance(value, bool):
            raise JobError(f"{where}: expected true or false, got {value!r}")
        return value
    if kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise JobError(f"{where}: expected an integer, got {value!r} ({_type_name(value)})")
        return value
    if kind is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise JobError(f"{where}: expected a number, got {value!r} ({_type_name(value)})")
        return float(value)
    if kind is str:
        if not isinstance(value, str):
            raise JobError(f"{where}: expected a string, got {value!r} ({_type_name(value)})")
        return value
    raise AssertionError(kind)


def _build_table(cls: type, raw: Any, where: str) -> Any:
    if not isinstance(raw, dict):
        raise JobError(f"{where}: expected a table, got {raw!r}")
    known = {f.name for f in fields(cls)}
    unknown = sorted(set(raw) - known)
    if unknown:
        raise JobError(f"{where}.{unknown[0]}: unknown key{unknown_key_hint(unknown[0], known)}")
    types = field_types(cls)
    values = {
        name: coerce_value(value, types[name], f"{where}.{name}") for name, value in raw.items()
    }
    return cls(**values)


def unknown_key_hint(key: str, known) -> str:
    """ " (did you mean 'x'? known keys: ...)" for a mistyped key."""
    close = difflib.get_close_matches(key, list(known), n=1, cutoff=0.6)
    guess = f"did you mean {close[0]!r}? " if close else ""
    return f" ({guess}known keys: {', '.join(sorted(known))})"


def _check_values(job: Job, source: str) -> None:
    at = f"{source}: "
    for prefix, config in (
        ("", job),
        ("search.", job.search),
        ("autoencoder.", job.autoencoder),
        ("coverage.", job.coverage),
    ):
        problem = check_options(config, at + prefix)
        if problem is not None:
            raise JobError(problem)
    # the checks that tie two keys together
    s, a = job.search, job.autoencoder
    if not s.archive_per_generation <= s.population // 2:
        raise JobError(
            f"{at}search.archive_per_generation: must be in [1, population // 2 = "
            f"{s.population // 2}] (the best replace as many worst), got "
            f"{s.archive_per_generation}"
        )
    if not 2 * s.archive_per_generation + s.archive_parents <= s.population:
        raise JobError(
            f"{at}search.archive_parents: must be in [0, population - 2 * "
            f"archive_per_generation = {s.population - 2 * s.archive_per_generation}] (the "
            f"archive's picks replace the worst that the best did not), got {s.archive_parents}"
        )
    if s.archive_parents and job.method == "rs":
        raise JobError(
            f"{at}search.archive_parents: rs draws a new population every generation, so it "
            f"has no parents to replace; leave it 0, got {s.archive_parents}"
        )
    if not job.checkpoint_interval <= a.train_interval:
        raise JobError(
            f"{at}checkpoint_interval: must be in [1, autoencoder.train_interval = "
            f"{a.train_interval}], got {job.checkpoint_interval}"
        )


def parse_job(text: str, source: str = "job") -> Job:
    """Parses and validates TOML ``text``; ``source`` names it in error messages.

    The environment's own options are checked when the environment is built (see
    :func:`taxons.run.session.validate`), which ``taxons start`` does before writing.
    """
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise JobError(f"{source}: not valid TOML: {exc}") from exc
    known = {f.name for f in fields(Job)}
    unknown = sorted(set(raw) - known)
    if unknown:
        raise JobError(f"{source}: {unknown[0]}: unknown key{unknown_key_hint(unknown[0], known)}")
    if "name" not in raw:
        raise JobError(f"{source}: name: missing (every job needs a name; it names the store)")
    top = {}
    types = field_types(Job)
    for f in fields(Job):
        if f.name in raw and "help" in f.metadata:
            top[f.name] = coerce_value(raw[f.name], types[f.name], f"{source}: {f.name}")
    tables = {
        "search": SearchConfig,
        "autoencoder": AutoencoderConfig,
        "coverage": CoverageConfig,
    }
    for key, cls in tables.items():
        if key in raw:
            top[key] = _build_table(cls, raw[key], f"{source}: {key}")
    if "environment" in raw:
        env = raw["environment"]
        if not isinstance(env, dict):
            raise JobError(f"{source}: environment: expected a table, got {env!r}")
        env = dict(env)
        name = coerce_value(env.pop("name", "maze"), str, f"{source}: environment.name")
        top["environment"] = EnvironmentConfig(name=name, options=env)
    job = Job(**top)
    _check_values(job, source)
    return job


def load_job(path: str | Path) -> Job:
    """Reads and validates the job file at ``path``."""
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise JobError(f"{path}: job file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise JobError(f"{path}: cannot read the job file: {exc}") from None
    job = parse_job(text, str(path))
    if ":" in job.environment.name:
        # a job file the user passed names its module: that is leave to import it
        allow_module(job.environment.name.partition(":")[0])
    return job
