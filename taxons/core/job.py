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
import math
import re
import tomllib
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import tomli_w

from taxons.core.methods import METHODS as _METHODS

__all__ = [
    "BACKENDS",
    "METHODS",
    "NAME_PATTERN",
    "INPUT_NORMALISATIONS",
    "TRAINING_SETS",
    "AutoencoderConfig",
    "CoverageConfig",
    "EnvironmentConfig",
    "Job",
    "JobError",
    "SearchConfig",
    "load_job",
    "parse_job",
]

#: Search methods this version implements (see :mod:`taxons.core.methods`).
METHODS = tuple(_METHODS)


class JobError(ValueError):
    """A job file that cannot be used; the message names the file and the key."""


@dataclass(frozen=True)
class SearchConfig:
    """The novelty-search loop (Algorithm 1). Names follow the paper."""

    population: int = 100  # M
    archive_per_generation: int = 5  # Q
    novelty_k: int = 15  # k
    mutation_rate: float = 0.2  # p_d
    mutation_sigma: float = 0.05


@dataclass(frozen=True)
class AutoencoderConfig:
    latent_dim: int = 10
    train_interval: int = 30  # I
    epochs: int = 5  # J
    learning_rate: float = 1e-3
    batch_size: int = 128
    precision: str = "fp32"
    device: str = "auto"
    code_activation: str = "linear"
    batch_norm: bool = False
    training_set: str = "archive"
    training_frames: int = 0
    output_bias: str = "default"
    input_normalisation: str = "per-pixel"
    input_std_floor: float = 0.1


@dataclass(frozen=True)
class EnvironmentConfig:
    name: str = "maze"
    options: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class CoverageConfig:
    grid: int = 50


@dataclass(frozen=True)
class Job:
    name: str
    seed: int = 0
    method: str = "taxons"
    generations: int = 1000
    checkpoint_interval: int = 1
    backend: str = "local"
    ray_address: str = ""
    search: SearchConfig = SearchConfig()
    autoencoder: AutoencoderConfig = AutoencoderConfig()
    environment: EnvironmentConfig = EnvironmentConfig()
    coverage: CoverageConfig = CoverageConfig()

    def with_overrides(self, **changes: Any) -> Job:
        """A copy with top-level values replaced (None leaves a value as it is), validated."""
        job = replace(self, **{k: v for k, v in changes.items() if v is not None})
        _check_values(job, "command line")
        return job

    def to_toml(self) -> str:
        """The job as TOML text; :func:`parse_job` reads it back to an equal job."""
        data = asdict(self)
        env = data.pop("environment")
        data["environment"] = {"name": env["name"], **env["options"]}
        return tomli_w.dumps(data)


def _type_name(value: Any) -> str:
    return type(value).__name__


def _coerce(value: Any, kind: type, where: str) -> Any:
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


#: what a name that becomes a directory or file name may be (a job's, a report comparison's)
NAME_PATTERN = r"[A-Za-z0-9][A-Za-z0-9._-]*"

#: what the autoencoder trains on every I generations: the buffer of the last I generations'
#: final frames (the paper's text), the buffer and every archived frame (the paper's code), or
#: the archive alone (see docs/notebook/README.md)
TRAINING_SETS = ("buffer", "buffer+archive", "archive")
#: "none": the frames as they are (the paper); "per-pixel": each pixel and colour standardised
#: by the training frames' mean and standard deviation (taxons.core.autoencoder)
INPUT_NORMALISATIONS = ("none", "per-pixel")

#: where evaluations run: this machine's worker processes, or the actors of a Ray cluster
BACKENDS = ("local", "ray")

_KINDS = {"int": int, "float": float, "str": str, "bool": bool}


def _build_table(cls: type, raw: Any, where: str) -> Any:
    if not isinstance(raw, dict):
        raise JobError(f"{where}: expected a table, got {raw!r}")
    known = {f.name: f for f in fields(cls)}
    unknown = sorted(set(raw) - set(known))
    if unknown:
        raise JobError(f"{where}.{unknown[0]}: unknown key{unknown_key_hint(unknown[0], known)}")
    values = {
        name: _coerce(value, _KINDS[known[name].type], f"{where}.{name}")
        for name, value in raw.items()
    }
    return cls(**values)


def unknown_key_hint(key: str, known) -> str:
    """ " (did you mean 'x'? known keys: ...)" for a mistyped key."""
    close = difflib.get_close_matches(key, list(known), n=1, cutoff=0.6)
    guess = f"did you mean {close[0]!r}? " if close else ""
    return f" ({guess}known keys: {', '.join(sorted(known))})"


def _require(condition: bool, where: str, message: str) -> None:
    if not condition:
        raise JobError(f"{where}: {message}")


def _check_values(job: Job, source: str) -> None:
    s, a, c = job.search, job.autoencoder, job.coverage
    at = f"{source}: "
    _require(
        bool(re.fullmatch(NAME_PATTERN, job.name)),
        at + "name",
        f"must be letters, digits, '.', '_' or '-' (it names the store), got {job.name!r}",
    )
    _require(0 <= job.seed < 2**63, at + "seed", f"must be in [0, 2**63), got {job.seed}")
    _require(
        job.method in METHODS,
        at + "method",
        f"unknown method {job.method!r} (known: {', '.join(METHODS)})",
    )
    _require(job.generations >= 1, at + "generations", f"must be at least 1, got {job.generations}")
    _require(s.population >= 2, at + "search.population", f"must be at least 2, got {s.population}")
    _require(
        1 <= s.archive_per_generation <= s.population // 2,
        at + "search.archive_per_generation",
        f"must be in [1, population // 2 = {s.population // 2}] (the best replace as many "
        f"worst), got {s.archive_per_generation}",
    )
    _require(s.novelty_k >= 1, at + "search.novelty_k", f"must be at least 1, got {s.novelty_k}")
    _require(
        0.0 <= s.mutation_rate <= 1.0,
        at + "search.mutation_rate",
        f"must be a probability in [0, 1], got {s.mutation_rate}",
    )
    _require(
        math.isfinite(s.mutation_sigma) and s.mutation_sigma >= 0,
        at + "search.mutation_sigma",
        f"must be a finite number >= 0, got {s.mutation_sigma}",
    )
    _require(
        a.latent_dim >= 1, at + "autoencoder.latent_dim", f"must be at least 1, got {a.latent_dim}"
    )
    _require(
        a.train_interval >= 1,
        at + "autoencoder.train_interval",
        f"must be at least 1, got {a.train_interval}",
    )
    _require(a.epochs >= 1, at + "autoencoder.epochs", f"must be at least 1, got {a.epochs}")
    _require(
        math.isfinite(a.learning_rate) and a.learning_rate > 0,
        at + "autoencoder.learning_rate",
        f"must be a finite number > 0, got {a.learning_rate}",
    )
    _require(
        a.batch_size >= 1, at + "autoencoder.batch_size", f"must be at least 1, got {a.batch_size}"
    )
    _require(
        a.precision in ("auto", "fp32", "bf16"),
        at + "autoencoder.precision",
        f"must be 'auto', 'fp32' or 'bf16', got {a.precision!r}",
    )
    _require(
        a.device == "auto" or bool(re.fullmatch(r"(cpu|cuda(:\d+)?)", a.device)),
        at + "autoencoder.device",
        f"must be 'auto', 'cpu' or 'cuda[:N]', got {a.device!r}",
    )
    _require(
        a.code_activation in ("selu", "linear"),
        at + "autoencoder.code_activation",
        f"must be 'selu' (the paper's) or 'linear', got {a.code_activation!r}",
    )
    _require(
        a.training_frames >= 0,
        at + "autoencoder.training_frames",
        f"must be 0 (the whole training set) or a positive count, got {a.training_frames}",
    )
    _require(
        a.output_bias in ("default", "frame-mean"),
        at + "autoencoder.output_bias",
        f"must be 'default' or 'frame-mean', got {a.output_bias!r}",
    )
    _require(
        a.input_normalisation in INPUT_NORMALISATIONS,
        at + "autoencoder.input_normalisation",
        f"must be one of {', '.join(map(repr, INPUT_NORMALISATIONS))}, "
        f"got {a.input_normalisation!r}",
    )
    _require(
        math.isfinite(a.input_std_floor) and a.input_std_floor > 0,
        at + "autoencoder.input_std_floor",
        f"must be a finite number > 0, got {a.input_std_floor}",
    )
    _require(
        a.training_set in TRAINING_SETS,
        at + "autoencoder.training_set",
        f"must be one of {', '.join(map(repr, TRAINING_SETS))}, got {a.training_set!r}",
    )
    _require(
        1 <= job.checkpoint_interval <= a.train_interval,
        at + "checkpoint_interval",
        f"must be in [1, autoencoder.train_interval = {a.train_interval}], "
        f"got {job.checkpoint_interval}",
    )
    _require(c.grid >= 1, at + "coverage.grid", f"must be at least 1, got {c.grid}")
    _require(
        job.backend in BACKENDS,
        at + "backend",
        f"must be one of {', '.join(map(repr, BACKENDS))}, got {job.backend!r}",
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
    for key in (
        "name",
        "seed",
        "method",
        "generations",
        "checkpoint_interval",
        "backend",
        "ray_address",
    ):
        if key in raw:
            top[key] = _coerce(
                raw[key],
                _KINDS[next(f.type for f in fields(Job) if f.name == key)],
                f"{source}: {key}",
            )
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
        name = _coerce(env.pop("name", "maze"), str, f"{source}: environment.name")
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
    return parse_job(text, str(path))
