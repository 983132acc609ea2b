import numpy as np
import pytest

from taxons.core.novelty import NoveltyIndex, novelty


def brute_force_novelty(descriptors, reference, k):
    out = []
    for d in descriptors:
        dist = np.sort(np.linalg.norm(reference - d, axis=1))
        # drop exactly one zero: the descriptor itself
        assert dist[0] == 0.0
        out.append(dist[1 : k + 1].mean())
    return np.array(out)


@pytest.mark.parametrize("n_archive", [0, 3, 50, 400])
def test_novelty_matches_brute_force(n_archive):
    rng = np.random.default_rng(n_archive)
    archive = rng.normal(size=(n_archive, 10))
    population = rng.normal(size=(30, 10))
    population[5] = population[4]  # identical outcomes: each still sees the other at 0
    population[7] = archive[0] if n_archive else population[7]
    reference = np.concatenate([archive, population])
    ours = novelty(population, reference, 15)
    np.testing.assert_allclose(ours, brute_force_novelty(population, reference, 15), rtol=1e-12)


def test_novelty_excludes_only_itself():
    reference = np.array([[0.0], [1.0], [3.0]])
    np.testing.assert_allclose(novelty(reference, reference, 1), [1.0, 1.0, 2.0])
    np.testing.assert_allclose(novelty(reference[:1], reference, 15), [2.0])  # all others
    assert novelty(reference[:1], reference[:1], 15).tolist() == [0.0]


def grow(rng, generations, q=5, population=100, dim=10):
    """Yields (population descriptors, archive before them) as a search produces them."""
    archive = np.zeros((0, dim), np.float32)
    for _ in range(generations):
        descriptors = rng.normal(size=(population, dim)).astype(np.float32)
        yield descriptors, archive
        archive = np.concatenate([archive, descriptors[:q]])


@pytest.mark.parametrize("rebuild_after", [0, 7, 64, 10_000])
def test_index_gives_novelty_to_the_bit_whenever_the_tree_was_built(rebuild_after):
    rng = np.random.default_rng(0)
    index = NoveltyIndex(k=15, rebuild_after=rebuild_after)
    for descriptors, archive in grow(rng, 40):
        expected = novelty(descriptors, np.concatenate([archive, descriptors]), 15)
        assert np.array_equal(index.novelty(descriptors, archive), expected)
    # rows went through both the kept tree and the per-call one
    assert index.builds > 1 if rebuild_after <= 64 else index.builds == 1


def test_small_archives_and_duplicates():
    index = NoveltyIndex(k=15)
    empty = np.zeros((0, 2))
    one = np.array([[1.0, 1.0]])
    assert index.novelty(one, empty).tolist() == [0.0]
    three = np.array([[0.0, 0.0], [1.0, 0.0], [3.0, 0.0]])
    np.testing.assert_allclose(index.novelty(three, empty), novelty(three, three, 15))
    index = NoveltyIndex(k=2)
    archive = np.array([[0.0, 0.0], [0.0, 0.0], [5.0, 0.0]])
    population = np.array([[0.0, 0.0], [4.0, 0.0]])
    reference = np.concatenate([archive, population])
    assert np.array_equal(index.novelty(population, archive), novelty(population, reference, 2))


def test_invalidate_after_the_archive_is_rewritten():
    rng = np.random.default_rng(1)
    archive = rng.normal(size=(500, 10))
    population = rng.normal(size=(100, 10))
    index = NoveltyIndex(k=15)
    index.novelty(population, archive)
    relabelled = archive * 3.0  # a training re-encoded every row
    stale = index.novelty(population, relabelled)
    index.invalidate()
    fresh = index.novelty(population, relabelled)
    expected = novelty(population, np.concatenate([relabelled, population]), 15)
    assert np.array_equal(fresh, expected) and not np.array_equal(stale, expected)
    with pytest.raises(ValueError, match="shrank"):
        index.novelty(population, relabelled[:10])


def test_answers_do_not_depend_on_threads():
    rng = np.random.default_rng(2)
    archive, population = rng.normal(size=(3000, 10)), rng.normal(size=(100, 10))
    one = NoveltyIndex(k=15, workers=1).novelty(population, archive)
    assert np.array_equal(one, NoveltyIndex(k=15, workers=-1).novelty(population, archive))


# in a child process: before the fix the autoencoder left denormals flushed for the whole
# thread, and the k-d tree's build over repeated values (clipped ns descriptors on a bound of
# 0) then recursed until the process died of a segmentation fault
REPEATED_VALUES_AFTER_THE_AUTOENCODER = """
import numpy as np
from taxons.core.autoencoder import Autoencoder
from taxons.core.novelty import novelty
frames = np.zeros((4, 64, 64, 3), np.uint8)
ae = Autoencoder(seed=0, batch_size=4)
ae.train(frames, epochs=1, rng=np.random.default_rng(0)), ae.encode(frames)
rows = np.zeros((18, 2), np.float32)
rows[:, 1] = 600.0
rows[[0, 3, 6, 15], 0] = [85.45, 93.11, 97.58, 96.53]
print(novelty(rows[6:], rows, 15)[:2])
"""


def test_the_tree_of_repeated_values_builds_after_the_autoencoder_has_run():
    import subprocess
    import sys

    child = subprocess.run(
        [sys.executable, "-c", REPEATED_VALUES_AFTER_THE_AUTOENCODER],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert child.returncode == 0, child.stderr[-2000:]
