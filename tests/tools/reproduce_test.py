import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from taxons.io.digest import load_digest, save_digest
from taxons.tools.reproduce import compare_runs, platform_difference
from tests.conftest import ROOT, run_taxons

NS_DIGEST = ROOT / "docs" / "results" / "maze-default-1000" / "runs" / "maze-ns-seed-0.run.npz"


def test_a_run_and_its_prefix_agree_and_a_change_is_found_where_it_is():
    digest = load_digest(NS_DIGEST)
    same = compare_runs(digest.cut(50), digest)
    assert same.identical and same.generations == 50
    assert "bit-identical over 50 generations" in same.describe()
    # one archived policy of generation 30 one ulp elsewhere
    moved = digest.cut(50)
    row = int(np.flatnonzero(moved.archive_generation == 30)[2])
    positions = moved.positions.copy()
    positions[row, 1] = np.nextafter(positions[row, 1], np.inf)
    found = compare_runs(replace(moved, positions=positions), digest)
    assert (found.diverged_at, found.row) == (30, row)
    assert "diverges at generation 30" in found.describe()
    # a coverage that differs from generation 12 on
    coverage = moved.coverage.copy()
    coverage[12:] += 0.04
    assert compare_runs(replace(moved, coverage=coverage), digest).diverged_at == 12
    with pytest.raises(ValueError, match="digest holds 1000"):
        compare_runs(replace(digest, coverage=np.zeros(1001)), digest)


def test_reproduce_refuses_what_it_cannot_run(tmp_path):
    more = run_taxons("reproduce", NS_DIGEST, "--generations", 1001, "--store", tmp_path / "s")
    assert more.returncode == 2 and "the digest holds 1000" in more.stderr
    broken = tmp_path / "x.run.npz"
    broken.write_bytes(b"not a zip")
    bad = run_taxons("reproduce", broken, "--store", tmp_path / "s")
    assert bad.returncode == 2 and "not a readable run digest" in bad.stderr
    assert not (tmp_path / "s").exists()


@pytest.mark.slow
def test_the_committed_ns_maze_run_reproduces_bit_for_bit(tmp_path):
    # NS never touches the autoencoder: its archive is the simulator's and the novelty
    # search's alone, which reproduce across CPUs (docs/reproducing.md)
    store = tmp_path / "again"
    result = run_taxons(
        "reproduce", NS_DIGEST, "--generations", 150, "--store", store, "--quiet", timeout=600
    )
    assert result.returncode == 0, result.stderr
    assert "maze-ns-seed-0.run.npz: bit-identical over 150 generations" in result.stdout
    assert Path(store / "archive.h5").exists()


def with_session(run, **changes):
    """``run`` with its first session's record changed (this platform's where it has none)."""
    from taxons.util.provenance import session_provenance

    first, *rest = json.loads(run.provenance) or [session_provenance(generation=0)]
    return replace(run, provenance=json.dumps([{**first, **changes}, *rest]))


def test_a_divergence_says_whether_the_digest_was_made_on_another_platform():
    digest = with_session(load_digest(NS_DIGEST))
    assert "made on this platform" in platform_difference(digest, digest)
    other = with_session(digest, cpu="Intel(R) Xeon(R) Platinum 8488C", torch_threads=7)
    said = platform_difference(other, digest)
    assert said.startswith("the digest was made on another platform (cpu, torch_threads differ)")
    assert "this run: Intel(R) Xeon(R) Platinum 8488C" in said
    # taxons' own version is the code reproducing, not the platform
    assert "this platform" in platform_difference(with_session(digest, taxons="9.9"), digest)
    unrecorded = replace(digest, provenance="[]")
    assert "does not record what it ran on" in platform_difference(digest, unrecorded)


@pytest.mark.slow
def test_reproduce_names_the_platform_a_diverging_digest_was_made_on(tmp_path):
    digest = load_digest(NS_DIGEST).cut(3)
    moved = digest.positions.copy()
    moved[-1, 0] = np.nextafter(moved[-1, 0], np.inf)  # the run's last archived policy
    made = tmp_path / "maze-ns-seed-0.run.npz"
    save_digest(with_session(replace(digest, positions=moved), cpu="another CPU"), made)
    result = run_taxons("reproduce", made, "--store", tmp_path / "again", "--quiet")
    assert result.returncode == 1, result.stderr
    assert "diverges at generation 2" in result.stdout
    note = result.stderr.strip().splitlines()[-1]
    assert note.startswith("taxons: note: the digest was made on another platform (cpu"), note
    assert note.count("another CPU") == 1 and "docs/reproducing.md" in note
