from importlib import metadata

import torch

from taxons.util.provenance import CPU_FLAGS, describe, session_provenance

AMX_CPUINFO = """processor\t: 0
model name\t: Intel(R) Xeon(R) Platinum 8481C
flags\t\t: fpu sse2 avx2 fma avx512f avx512_bf16 amx_tile amx_bf16 avx512_vnni
processor\t: 1
model name\t: Intel(R) Xeon(R) Platinum 8481C
flags\t\t: fpu sse2 avx2 fma avx512f avx512_bf16 amx_tile amx_bf16 avx512_vnni
"""


def test_the_record_names_what_changes_the_bits(tmp_path):
    cpuinfo = tmp_path / "cpuinfo"
    cpuinfo.write_text(AMX_CPUINFO)
    record = session_provenance(generation=7, cpuinfo=cpuinfo)
    assert record["generation"] == 7
    assert record["cpu"] == "Intel(R) Xeon(R) Platinum 8481C"
    # only the flags that pick torch's kernels, in a fixed order
    assert record["cpu_flags"] == list(CPU_FLAGS)
    assert record["torch_threads"] == torch.get_num_threads()
    for name in ("torch", "numpy", "numba", "mujoco", "pybullet"):
        assert record[name] == metadata.version(name)
    line = describe(record)
    assert "Intel(R) Xeon(R) Platinum 8481C" in line and "amx_tile" in line
    assert f"torch {metadata.version('torch')}" in line


def test_a_cpu_without_the_flags_or_cpuinfo_is_said_so(tmp_path):
    cpuinfo = tmp_path / "cpuinfo"
    cpuinfo.write_text("model name\t: AMD EPYC\nflags\t\t: fpu sse2\n")
    record = session_provenance(generation=0, cpuinfo=cpuinfo)
    assert record["cpu"] == "AMD EPYC" and record["cpu_flags"] == []
    assert "none of avx2" in describe(record)
    missing = session_provenance(generation=0, cpuinfo=tmp_path / "absent")
    assert missing["cpu_flags"] == [] and missing["cpu"]
