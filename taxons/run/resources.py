"""What a job will need, checked before anything is written: memory, the device, workers.

A job whose values are each valid can still be impossible on the machine that runs it: a
latent code of 10^8 units (the autoencoder's two code layers alone are 10^11 bytes), a
coverage grid of 10^5 x 10^5 cells, a population of ten million. Without a check those pass
validation, create a store, and then fail with a traceback when the allocation comes, leaving
the store behind. :func:`check_resources` estimates the memory a run holds at its largest (at
the end of its budget, when the archive is whole) and refuses a job that cannot fit, naming
the key that makes it so.

The estimate counts what grows with the job's values, not the interpreter and libraries
(about 0.5-1 GB, the same for every job); it is a lower bound, meant to catch the impossible,
not to budget a machine to the byte.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

from taxons.core.job import Job, JobError
from taxons.core.methods import METHODS, descriptor_dim
from taxons.envs.environment import FRAME_SHAPE, EnvironmentSpec

__all__ = ["MemoryEstimate", "available_memory", "check_resources", "estimate_memory"]

FRAME_BYTES = int(FRAME_SHAPE[0] * FRAME_SHAPE[1] * FRAME_SHAPE[2])


@dataclass(frozen=True)
class MemoryEstimate:
    """Bytes a run holds at its largest, by part.

    Attributes:
        parts: part -> (bytes, the job key that sets it).
    """

    parts: dict[str, tuple[int, str]]

    @property
    def total(self) -> int:
        return sum(size for size, _ in self.parts.values())

    def largest(self) -> tuple[str, int, str]:
        name = max(self.parts, key=lambda n: self.parts[n][0])
        size, key = self.parts[name]
        return name, size, key


def _autoencoder_parameters(job: Job) -> int:
    """The network's parameter count, from a network built on torch's meta device (shapes
    only, no memory), so the count follows the architecture whatever its options."""
    import torch

    from taxons.core.autoencoder import AutoencoderNet

    with torch.device("meta"):
        net = AutoencoderNet.from_config(job.autoencoder)
    return sum(p.numel() for p in net.parameters())


def estimate_memory(job: Job, spec: EnvironmentSpec) -> MemoryEstimate:
    """The memory a run of ``job`` holds at the end of its budget (see the module)."""
    s, a = job.search, job.autoencoder
    m, p = s.population, spec.param_count
    latent = descriptor_dim(job.method, latent_dim=a.latent_dim, param_count=p)
    archived = s.archive_per_generation * job.generations
    row = FRAME_BYTES + 4 * (p + latent + 2 + 3)  # params, code, position, score and the rest
    parts = {
        # parents and offspring with their frames, codes and novelty
        "the population": (2 * m * (4 * p + FRAME_BYTES + 8 * latent), "search.population"),
        "the archive": (archived * row, "generations"),
        "the coverage grid": (8 * job.coverage.grid**2, "coverage.grid"),
        # k-d trees over the archive and population (float64 copies of the codes, twice)
        "the novelty index": (16 * (archived + m) * latent, "autoencoder.latent_dim"),
    }
    if METHODS[job.method].uses_autoencoder:
        # weights, gradients and Adam's two moments, float32
        parts["the autoencoder"] = (16 * _autoencoder_parameters(job), "autoencoder.latent_dim")
        frames = {
            "buffer": a.train_interval * m,
            "buffer+archive": a.train_interval * m + archived,
            "archive": archived,
        }[a.training_set]
        if a.training_frames:
            frames = min(frames, a.training_frames)
        # the training set as uint8, plus the buffer's frames kept for the next training;
        # named by the key that makes most of it (the population makes the buffer)
        kept = a.train_interval * m
        parts["the training frames"] = (
            (frames + kept) * FRAME_BYTES,
            "search.population"
            if a.training_set == "buffer" or kept >= frames
            else "autoencoder.training_set",
        )
    return MemoryEstimate(parts)


def available_memory() -> int | None:
    """Bytes of memory the kernel says are available for a new process (Linux's
    MemAvailable), or the free physical pages elsewhere; None when neither is known."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def _size(n: float) -> str:
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if n < 1024 or unit == "PiB":
            return f"{n:.1f} {unit}" if unit != "B" else f"{int(n)} B"
        n /= 1024
    return f"{n:.1f} PiB"


def check_device(job: Job, source: str) -> None:
    """Refuses an autoencoder device this machine does not have.

    Raises:
        JobError: ``autoencoder.device`` names CUDA (or a CUDA index) that is not there.
    """
    device = job.autoencoder.device
    if not device.startswith("cuda"):
        return
    import torch

    count = torch.cuda.device_count() if torch.cuda.is_available() else 0
    index = int(device.partition(":")[2] or 0)
    if index >= count:
        have = f"has {count} CUDA device{'s' if count != 1 else ''}" if count else "has no CUDA"
        raise JobError(
            f"{source}: autoencoder.device: {device!r}, but this machine {have} (torch "
            f"{torch.__version__}); use 'auto' or 'cpu'"
        )


def check_resources(
    job: Job, spec: EnvironmentSpec, source: str, *, workers: int | None = None
) -> MemoryEstimate:
    """Checks that ``job`` can run here; call it before writing anything.

    Args:
        job: the job, already validated.
        spec: its environment's spec.
        source: names the job in messages (its file, or the store it is read from).
        workers: the ``--workers`` asked for (None: the default).

    Raises:
        JobError: more workers than policies in a generation, a missing CUDA device, or a
            memory estimate above what the machine has available; the message gives the
            estimate and the key that makes it so large.
    """
    if workers is not None and workers > job.search.population:
        raise JobError(
            f"--workers {workers}: more than the job's population ({job.search.population} "
            f"policies a generation), so at most {job.search.population} could ever be busy"
        )
    check_device(job, source)
    estimate = estimate_memory(job, spec)
    available = available_memory()
    if available is not None and estimate.total > available:
        name, size, key = estimate.largest()
        raise JobError(
            f"{source}: {key}: the run would need at least {_size(estimate.total)} of memory "
            f"({name}: {_size(size)}), more than the {_size(available)} available here"
        )
    return estimate
