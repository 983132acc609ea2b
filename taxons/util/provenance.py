"""What a run session ran on: package versions, the CPU features that pick torch's kernels,
and torch's thread count.

A run is bit-reproducible on one machine with the same packages and thread count. Across
machines the simulators agree (they use no CPU-specific kernels in what they return), but
torch's matmul and convolution kernels differ between AVX2, AVX-512 and AMX CPUs and with the
number of threads, so anything the autoencoder touches can drift after hundreds of
generations. The store keeps one :func:`session_provenance` record per session (start and each
resume), so that a reader can tell why two runs of the same seed differ.
"""

from __future__ import annotations

import platform
import sys
from importlib import metadata
from pathlib import Path

__all__ = ["PACKAGES", "CPU_FLAGS", "session_provenance", "describe"]

#: the distributions whose versions can change a run's bits
PACKAGES = ("taxons", "torch", "numpy", "numba", "scipy", "mujoco", "pybullet", "h5py")

#: the /proc/cpuinfo flags that change which kernels torch (oneDNN, its own vectorised code)
#: runs; avx2 and fma are the floor every x86-64 wheel of torch needs for its fast paths
CPU_FLAGS = ("avx2", "fma", "avx512f", "avx512_bf16", "avx512_vnni", "amx_tile", "amx_bf16")


def _version(name: str) -> str:
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return "not installed"


def _cpu(cpuinfo: Path) -> tuple[str, list[str]]:
    try:
        text = cpuinfo.read_text()
    except OSError:
        return platform.processor() or "unknown", []
    model, flags = "unknown", set()
    for line in text.splitlines():
        key, _, value = line.partition(":")
        key = key.strip()
        if key == "model name" and model == "unknown":
            model = value.strip()
        elif key in ("flags", "Features") and not flags:
            flags = set(value.split())
    return model, [f for f in CPU_FLAGS if f in flags]


def session_provenance(*, generation: int, cpuinfo: Path = Path("/proc/cpuinfo")) -> dict:
    """The record of a session that begins at ``generation`` in this process.

    Keys: ``generation``, ``python``, ``machine`` (the architecture), ``cpu`` (its model
    name), ``cpu_flags`` (those of :data:`CPU_FLAGS` the CPU has), ``torch_cpu_capability``
    (the kernel family torch dispatches to: ``AVX2``, ``AVX512``, ...), ``torch_threads``, and
    one key per distribution in :data:`PACKAGES` with its version. Plain strings and ints, so
    it serialises as JSON.
    """
    import torch

    model, flags = _cpu(cpuinfo)
    try:
        capability = str(torch.backends.cpu.get_cpu_capability())
    except AttributeError:  # torch < 2.1
        capability = "unknown"
    record: dict = {
        "generation": int(generation),
        "python": sys.version.split()[0],
        "machine": platform.machine(),
        "cpu": model,
        "cpu_flags": flags,
        "torch_cpu_capability": capability,
        "torch_threads": int(torch.get_num_threads()),
    }
    record.update({name: _version(name) for name in PACKAGES})
    return record


def describe(record: dict) -> str:
    """One line for a reader: what changes the bits, in a few words."""
    packages = ", ".join(f"{n} {record.get(n, '?')}" for n in PACKAGES if n != "taxons")
    flags = " ".join(record.get("cpu_flags", [])) or "none of " + " ".join(CPU_FLAGS)
    return (
        f"{record.get('cpu', 'unknown')} ({record.get('torch_cpu_capability', '?')} kernels; "
        f"{flags}), {record.get('torch_threads', '?')} torch thread(s); {packages}"
    )
