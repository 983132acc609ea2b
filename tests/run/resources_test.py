import pytest

import taxons.run.resources as resources
from taxons.core.autoencoder import AutoencoderNet
from taxons.core.job import JobError, load_job, parse_job
from taxons.envs.maze import HardMaze
from taxons.run.resources import check_resources, estimate_memory
from tests.conftest import ROOT, SMOKE_JOB

GIB = 2**30


def _job(extra: str = "", base=SMOKE_JOB):
    return parse_job(base.read_text() + extra)


def test_the_shipped_jobs_need_little_memory():
    for name in ("maze", "maze-paper", "maze-smoke"):
        job = load_job(ROOT / "jobs" / f"{name}.toml")
        assert estimate_memory(job, HardMaze().spec).total < 1 * GIB


def test_the_autoencoder_part_follows_its_parameter_count():
    # weights, gradients and Adam's two moments: 16 bytes a parameter of the real network
    real = sum(p.numel() for p in AutoencoderNet(latent_dim=10).parameters())
    small = estimate_memory(_job(), HardMaze().spec).parts["the autoencoder"][0]
    assert small == 16 * real
    wide = SMOKE_JOB.read_text().replace("batch_size = 64", "batch_size = 64\nlatent_dim = 1000")
    large = estimate_memory(parse_job(wide), HardMaze().spec).parts["the autoencoder"][0]
    assert large - small == pytest.approx(16 * (2 * 256 * 990 + 990), rel=1e-6)


@pytest.mark.parametrize(
    "text, key",
    [
        ("[coverage]\ngrid = 100000\n", "coverage.grid"),
        (None, "autoencoder.latent_dim"),
        (None, "search.population"),
    ],
)
def test_impossible_jobs_are_refused_naming_the_key(monkeypatch, text, key):
    monkeypatch.setattr(resources, "available_memory", lambda: 16 * GIB)
    source = SMOKE_JOB.read_text()
    if key == "autoencoder.latent_dim":
        source = source.replace("batch_size = 64", "batch_size = 64\nlatent_dim = 100000000")
    elif key == "search.population":
        source = source.replace("population = 40", "population = 10000000")
    else:
        source += text
    with pytest.raises(
        JobError,
        match=rf"^job\.toml: {key}: the run would need at least .* "
        r"available here$",
    ):
        check_resources(parse_job(source), HardMaze().spec, "job.toml")


def test_an_unknown_available_memory_checks_nothing_else(monkeypatch):
    monkeypatch.setattr(resources, "available_memory", lambda: None)
    job = _job("[coverage]\ngrid = 100000\n")
    assert check_resources(job, HardMaze().spec, "job.toml").total > 64 * GIB


def test_more_workers_than_policies_and_a_missing_cuda_are_refused(monkeypatch):
    job = _job()
    with pytest.raises(JobError, match=r"--workers 41: more than the job's population \(40"):
        check_resources(job, HardMaze().spec, "job.toml", workers=41)
    check_resources(job, HardMaze().spec, "job.toml", workers=40)
    import torch

    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    cuda = parse_job(
        SMOKE_JOB.read_text().replace("batch_size = 64", 'batch_size = 64\ndevice = "cuda:1"')
    )
    with pytest.raises(
        JobError, match=r"autoencoder.device: 'cuda:1', but this machine has no CUDA"
    ):
        check_resources(cuda, HardMaze().spec, "job.toml")
