"""The job file's options, each defined once: its type (a ``Literal`` for a choice), its
bounds and its help live on the config dataclass's field (:func:`option`), and validation
(:func:`check_options`), the job-key reference (:func:`reference_markdown`,
``docs/job-keys.md``), the autoencoder (``Autoencoder.from_config``) and the resource checks
read them from there.

A field's metadata holds ``help``, and any of ``min`` / ``max`` (inclusive bounds),
``above`` (a strict lower bound), ``finite`` (no NaN or infinity), ``pattern`` (a regular
expression the whole string must match), ``choices`` (the values allowed, where they are not
a ``Literal`` type's: the methods' registry) and ``message`` (what a failed check says, where
the bounds alone would say too little).
"""

from __future__ import annotations

import math
import re
import typing
from dataclasses import MISSING, dataclass, field, fields
from functools import cache
from typing import Any, Literal

__all__ = [
    "BackendName",
    "CodeActivation",
    "InputNormalisation",
    "OutputBias",
    "PositionDescriptor",
    "Precision",
    "TrainingSet",
    "AutoencoderConfig",
    "CoverageConfig",
    "EnvironmentConfig",
    "SearchConfig",
    "check_options",
    "choices",
    "field_types",
    "option",
    "option_problem",
    "reference_markdown",
]

#: how the autoencoder computes: fp32, bf16 autocast where the hardware has it, or fp32
Precision = Literal["auto", "fp32", "bf16"]
#: what follows the code layer: nothing, or the paper's SELU (which saturates, docs/notebook)
CodeActivation = Literal["selu", "linear"]
#: the output layer's bias: PyTorch's initialisation, or the frames' mean at the first training
OutputBias = Literal["default", "frame-mean"]
#: what the autoencoder trains on every I generations: the archive's frames, the buffer of the
#: last I generations' frames (the paper's text), or both (the paper's code)
TrainingSet = Literal["buffer", "buffer+archive", "archive"]
#: the frames as they are (the paper), or each pixel and colour standardised by the training
#: frames' mean and spread
InputNormalisation = Literal["none", "per-pixel"]
#: ns's outcome descriptor: the final (x, y) as simulated, or clipped into the environment's
#: bounds (the coverage region), where an outcome can end far outside them
PositionDescriptor = Literal["raw", "clipped"]
#: where evaluations run: this machine's worker processes, or the actors of a Ray cluster
BackendName = Literal["local", "ray"]


#: the most torch threads a run may ask for (a recorded count comes from another machine, so
#: the bound is stated, not this machine's cores: more threads than cores still reproduce)
MAX_THREADS = 256

#: the most steps an episode may have (the shipped jobs run 1000 to 2000; at 10**12 a
#: generation never ended)
MAX_STEPS = 100_000


def option(default: Any, help: str, **checks: Any) -> Any:
    """A config field: its default, its help and its checks (see the module)."""
    unknown = set(checks) - {
        "min",
        "max",
        "above",
        "finite",
        "pattern",
        "choices",
        "message",
        "off_or_min",
    }
    if unknown:
        raise TypeError(f"unknown checks {sorted(unknown)}")
    return field(default=default, metadata={"help": help, **checks})


@dataclass(frozen=True)
class SearchConfig:
    """The novelty-search loop (Algorithm 1). Names follow the paper."""

    population: int = option(100, "M: policies evaluated each generation", min=2)
    archive_per_generation: int = option(
        5, "Q: the best that enter the archive and replace as many of the worst", min=1
    )
    novelty_k: int = option(15, "k: nearest neighbours of the novelty score", min=1)
    mutation_rate: float = option(
        0.2,
        "p_d: the chance that each parameter mutates",
        min=0.0,
        max=1.0,
        message="must be a probability in [0, 1]",
    )
    mutation_sigma: float = option(
        0.05, "standard deviation of the mutation noise", min=0.0, finite=True
    )
    archive_parents: int = option(
        0,
        "R: after the Q best replace the Q worst, the R next worst are replaced by copies of "
        "the archive's R most novel policies (0: the paper's loop, where offspring come from "
        "the population alone)",
        min=0,
    )
    position_descriptor: PositionDescriptor = option(
        "raw",
        "ns's descriptor: the final (x, y) as simulated, or clipped into the bounds (the cube "
        "'on the table' where it can fall off it)",
    )


@dataclass(frozen=True)
class AutoencoderConfig:
    """The autoencoder and its training (Section IV); the defaults are ``jobs/maze.toml``'s,
    which departs from the paper in three keys (``code_activation``, ``training_set``,
    ``input_normalisation``; ``jobs/*-paper.toml`` spell out the paper's)."""

    latent_dim: int = option(10, "size of the outcome descriptor (the code)", min=1)
    train_interval: int = option(30, "I: generations buffered between trainings", min=1)
    epochs: int = option(5, "J: epochs of each training", min=1)
    learning_rate: float = option(1e-3, "Adam's learning rate", above=0.0, finite=True)
    batch_size: int = option(128, "minibatch size of training and inference", min=1)
    precision: Precision = option(
        "fp32",
        "bf16: autocast where the hardware computes in bf16 (fp32 elsewhere); auto: fp32",
    )
    device: str = option(
        "auto",
        "auto (CUDA when present), cpu or cuda[:N]",
        pattern=r"auto|cpu|cuda(:\d+)?",
        message="must be 'auto', 'cpu' or 'cuda[:N]'",
    )
    code_activation: CodeActivation = option(
        "linear", "after the code layer: nothing, or the paper's SELU (which saturates)"
    )
    batch_norm: bool = option(
        False, "a BatchNorm after every convolution, as the paper's code had"
    )
    training_set: TrainingSet = option(
        "archive", "the frames a training sees: the paper's text is buffer, its code both"
    )
    training_frames: int = option(
        0, "frames drawn from the training set for each training (0: all of it)", min=0
    )
    output_bias: OutputBias = option(
        "default", "frame-mean: the output bias set to the frames' mean at the first training"
    )
    input_normalisation: InputNormalisation = option(
        "per-pixel", "each pixel standardised by the training frames (the paper: none)"
    )
    input_std_floor: float = option(
        0.1,
        "added to each pixel's spread: a pixel weighs at most (1 / floor)^2 in the loss",
        above=0.0,
        finite=True,
    )
    divergence_guard: float = option(
        0.0,
        "undo a training that ends its frames' loss above this multiple of where it started "
        "(0: off; else at least 1: below 1 it would undo trainings that lowered it)",
        finite=True,
        off_or_min=1.0,
    )


@dataclass(frozen=True)
class EnvironmentConfig:
    """The environment (``name``: registered, or ``module:Class``); the table's other keys
    are the environment's own options (``docs/environments.md``), which it validates when
    it is built."""

    name: str = option("maze", "maze, ant, kuka, gym, or a module:Class of your own")
    options: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class CoverageConfig:
    """The coverage metric."""

    grid: int = option(50, "cells per side of the grid over the ground truth's bounds", min=1)


@cache
def field_types(cls: type) -> dict[str, Any]:
    """Each field's type, evaluated (the annotations are strings here)."""
    return typing.get_type_hints(cls)


def choices(kind: Any, meta: typing.Mapping | None = None) -> tuple[Any, ...] | None:
    """The values a field of type ``kind`` (and metadata ``meta``) allows: its ``Literal``
    type's or its ``choices``; None when any value of its type goes."""
    if typing.get_origin(kind) is Literal:
        return typing.get_args(kind)
    return tuple(meta["choices"]) if meta and "choices" in meta else None


def _problem(value: Any, meta: typing.Mapping, allowed: tuple | None) -> str | None:
    if allowed is not None and value not in allowed:
        return f"must be one of {', '.join(map(repr, allowed))}"
    if "pattern" in meta and not re.fullmatch(meta["pattern"], value):
        return f"must match {meta['pattern']!r}"
    finite = "a finite number " if meta.get("finite") else ""
    if finite and not math.isfinite(value):
        return f"must be {finite.strip()}"
    lo, hi = meta.get("min"), meta.get("max")
    if lo is not None and hi is not None and not lo <= value <= hi:
        return f"must be in [{lo:g}, {hi:g}]"
    if lo is not None and hi is None and not value >= lo:
        return f"must be {finite}>= {lo:g}" if finite else f"must be at least {lo:g}"
    if "above" in meta and not value > meta["above"]:
        return f"must be {finite}> {meta['above']:g}"
    off = meta.get("off_or_min")
    if off is not None and value != 0 and not value >= off:
        return f"must be 0 (off) or at least {off:g}"
    return None


def option_problem(config_class: type, name: str, value: Any) -> str | None:
    """The problem with ``value`` for ``config_class``'s field ``name`` (its checks, as a job
    file is checked), or None: for the parts that take a config's value as an argument."""
    meta = next(f.metadata for f in fields(config_class) if f.name == name)
    problem = _problem(value, meta, choices(field_types(config_class)[name], meta))
    return None if problem is None else meta.get("message", problem)


def check_options(config: Any, where: str) -> str | None:
    """The first problem with ``config``'s values against its fields' checks, as
    ``"key: message, got value"`` (``where`` prefixed to the key), or None when every value
    passes."""
    types = field_types(type(config))
    for f in fields(config):
        value, meta = getattr(config, f.name), f.metadata
        problem = _problem(value, meta, choices(types[f.name], meta))
        if problem is not None:
            return f"{where}{f.name}: {meta.get('message', problem)}, got {value!r}"
    return None


def _type_words(kind: Any, meta: typing.Mapping) -> str:
    allowed = choices(kind, meta)
    if allowed is not None:
        return " \\| ".join(f'`"{v}"`' for v in allowed)
    return {int: "integer", float: "number", str: "string", bool: "true or false"}.get(
        kind, "table"
    )


def _bounds_words(meta: typing.Mapping) -> str:
    words = []
    if "min" in meta and "max" in meta:
        words.append(f"in [{meta['min']}, {meta['max']}]")
    elif "min" in meta:
        words.append(f">= {meta['min']}")
    if "above" in meta:
        words.append(f"> {meta['above']}")
    if meta.get("finite"):
        words.append("finite")
    if "off_or_min" in meta:
        words.append(f"0 or >= {meta['off_or_min']}")
    if "pattern" in meta:
        words.append(f"matches `{meta['pattern']}`")
    return ", ".join(words)


def _default_words(f) -> str:
    if f.default is MISSING and f.default_factory is MISSING:
        return "required"
    default = f.default if f.default is not MISSING else f.default_factory()
    if isinstance(default, bool):
        return "`true`" if default else "`false`"
    if isinstance(default, str):
        return f'`"{default}"`'
    return f"`{default}`"


def reference_markdown(tables: dict[str, type]) -> str:
    """The job file's keys as Markdown tables, one per table of ``tables`` ("" for the top
    level): key, type or choices, default, bounds, help. ``docs/job-keys.md`` is this text
    (a test keeps it so)."""
    out = []
    for table, cls in tables.items():
        out.append(f"## {'[' + table + ']' if table else 'Top-level keys'}\n")
        doc = (cls.__doc__ or "").strip().replace("\n    ", "\n")
        if table and doc:
            out.append(doc + "\n")
        out.append("| key | type | default | bounds | meaning |")
        out.append("| --- | --- | --- | --- | --- |")
        types = field_types(cls)
        for f in fields(cls):
            if "help" not in f.metadata:
                continue
            out.append(
                f"| `{f.name}` | {_type_words(types[f.name], f.metadata)} | {_default_words(f)} | "
                f"{_bounds_words(f.metadata)} | {f.metadata['help']} |"
            )
        out.append("")
    return "\n".join(out)
