"""What defines each of the paper's eight methods, checked on short maze runs."""

import copy

import numpy as np
import pytest
import torch

import taxons.core.search as search_module
from taxons.core.job import parse_job
from taxons.core.methods import METHODS, NOVELTY, RANDOM, SURPRISE, descriptor_dim
from taxons.core.novelty import NoveltyIndex
from taxons.core.search import novelty
from taxons.envs.maze import HardMaze
from taxons.run.pool import InProcessPool
from tests.conftest import make_run
from tests.core.search_test import SMALL_JOB

GENERATIONS = 6  # three trainings at train_interval = 2


def run(tmp_path, method, monkeypatch=None, generations=GENERATIONS):
    job = parse_job(SMALL_JOB).with_overrides(method=method, generations=generations)
    env = HardMaze(**job.environment.options)
    with make_run(job, env, tmp_path / method) as r:
        # the whole autoencoder, the per-pixel normalisation included (None before a training)
        initial_state = copy.deepcopy(r.state.autoencoder.state_dict())
        r.execute(InProcessPool(env), generations=generations)
        history, archive = r.store.history(), r.store.archive()
    return r.state, env, history, archive, initial_state


def weights_equal(a, b):
    return all(torch.equal(a[k], b[k]) for k in a)


@pytest.mark.slow
def test_every_method_is_known_and_archives_q_per_generation(tmp_path):
    assert sorted(METHODS) == sorted(["taxons", "taxo-n", "taxo-s", "nt", "ns", "pns", "rns", "rs"])
    for method in METHODS:
        _, env, history, archive, _ = run(tmp_path, method, generations=3)
        assert history["archive_size"].tolist() == [3, 6, 9]
        width = descriptor_dim(method, latent_dim=10, param_count=env.spec.param_count)
        assert archive["latents"].shape == (9, width)


@pytest.mark.slow
def test_taxons_mixes_and_trains(tmp_path):
    search, _, history, _, initial = run(tmp_path, "taxons", generations=24)
    assert search.autoencoder.trainings == 12
    assert (history["metric"][:2] == NOVELTY).all()
    assert {NOVELTY, SURPRISE} == set(history["metric"][2:].tolist())
    assert not weights_equal(initial["net"], search.autoencoder.net.state_dict())


@pytest.mark.slow
def test_taxo_n_uses_only_novelty_and_trains(tmp_path):
    search, _, history, archive, initial = run(tmp_path, "taxo-n")
    assert (history["metric"] == NOVELTY).all() and (archive["metric"] == NOVELTY).all()
    assert search.autoencoder.trainings == 3
    assert not weights_equal(initial["net"], search.autoencoder.net.state_dict())


@pytest.mark.slow
def test_taxo_s_uses_only_surprise_from_the_start(tmp_path):
    search, _, history, archive, initial = run(tmp_path, "taxo-s")
    assert (history["metric"] == SURPRISE).all()
    assert search.autoencoder.trainings == 3
    # generation 0 selected by the random network's reconstruction error, best first
    search.autoencoder.load_state_dict(initial)
    first = archive["generation"] == 0
    _, surprise = search.autoencoder.describe(archive["frames"][first])
    np.testing.assert_allclose(archive["score"][first], surprise, rtol=1e-5)
    assert (np.diff(archive["score"][first]) <= 0).all()


def test_nt_never_updates_its_weights(tmp_path):
    search, _, history, archive, initial = run(tmp_path, "nt")
    assert search.autoencoder.trainings == 0
    assert np.isnan(history["ae_loss"]).all()
    assert weights_equal(initial["net"], search.autoencoder.net.state_dict())
    # its descriptors are the random network's codes of the frames
    codes, _ = search.autoencoder.describe(archive["frames"])
    np.testing.assert_allclose(archive["latents"], codes, rtol=1e-5, atol=1e-6)


def test_ns_describes_by_ground_truth(tmp_path):
    _, _, history, archive, _ = run(tmp_path, "ns")
    assert np.array_equal(archive["latents"], archive["positions"])
    assert (history["metric"] == NOVELTY).all()


def test_pns_describes_by_parameters(tmp_path):
    _, _, _, archive, _ = run(tmp_path, "pns")
    assert np.array_equal(archive["latents"], archive["params"])


def test_rns_descriptors_are_random_and_blind_to_the_outcome(tmp_path, monkeypatch):
    seen = []
    real = NoveltyIndex.novelty

    def spy(self, descriptors, archive):
        seen.append(descriptors.copy())
        return real(self, descriptors, archive)

    monkeypatch.setattr(NoveltyIndex, "novelty", spy)
    _, _, _, archive, _ = run(tmp_path, "rns")
    latents = archive["latents"]
    assert latents.shape[1] == 10 and latents.min() >= 0 and latents.max() < 1
    # the population's descriptors each generation are fresh uniform draws
    drawn = np.concatenate(seen)
    assert abs(drawn.mean() - 0.5) < 0.05 and len(np.unique(drawn)) == drawn.size
    # and unrelated to the outcome: nothing about positions predicts them
    corr = np.corrcoef(archive["positions"][:, 0], latents[:, 0])[0, 1]
    assert abs(corr) < 0.6


def test_rs_ignores_every_score_and_draws_new_policies(tmp_path, monkeypatch):
    def forbidden(*args, **kwargs):
        raise AssertionError("rs must not compute novelty or describe frames")

    monkeypatch.setattr(search_module, "novelty", forbidden)
    monkeypatch.setattr(NoveltyIndex, "novelty", forbidden)
    monkeypatch.setattr(search_module.Autoencoder, "describe", forbidden)
    _, _, history, archive, _ = run(tmp_path, "rs")
    assert (history["metric"] == RANDOM).all()
    assert np.isnan(archive["latents"]).all()
    # every generation's archived policies are drawn from the prior, not mutated from the
    # last: no archived policy is within mutation distance of any earlier one
    params = archive["params"].reshape(GENERATIONS, 3, -1)
    for g in range(1, GENERATIONS):
        gaps = np.abs(params[g][:, None] - params[:g].reshape(-1, params.shape[-1])[None])
        assert (gaps.max(axis=2) > 1.0).all()


def test_ns_needs_ground_truth():
    pytest.importorskip("gymnasium")
    from taxons.core.job import JobError
    from taxons.run.validation import check_environment

    job = parse_job('name = "x"\nmethod = "ns"\n[environment]\nname = "gym"\nid = "Reacher-v5"\n')
    with pytest.raises(JobError, match="'ns' searches on the ground-truth position"):
        check_environment(job, "x.toml")


@pytest.mark.slow
def test_runs_are_reproducible_for_every_method(tmp_path):
    for method in ("rns", "rs", "taxo-s"):
        a = run(tmp_path / "a", method, generations=4)[3]
        b = run(tmp_path / "b", method, generations=4)[3]
        assert np.array_equal(a["params"], b["params"])
        np.testing.assert_array_equal(a["latents"], b["latents"])


def test_novelty_of_pns_is_in_parameter_space():
    rng = np.random.default_rng(0)
    params = rng.normal(size=(20, 42))
    scores = novelty(params, params, 15)
    assert scores.shape == (20,) and (scores > 0).all()
