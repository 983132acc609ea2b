"""A run's session (taxons.run.session): start, execute, stop, resume, and the errors it gives."""

import errno
import subprocess
import sys

import numpy as np
import pytest

from taxons.core.job import parse_job
from taxons.envs.maze import HardMaze
from taxons.io.store import ARCHIVE_FIELDS, Store
from taxons.run.pool import InProcessPool, PoolError
from taxons.run.session import RunComplete, resume_run, start_run
from taxons.run.validation import RunError, validate
from tests.conftest import TINY_JOB

JOB = parse_job(TINY_JOB)  # 4 generations of 20, trainings every 2


def contents(path):
    with Store.open(path) as store:
        archive, history = store.archive(), store.history()
    kept = {k: v for k, v in history.items() if k != "wall_time" and not k.startswith("time_")}
    return {**{k: archive[k] for k in ARCHIVE_FIELDS}, **kept}


def assert_same_run(a, b):
    x, y = contents(a), contents(b)
    for name in x:
        assert np.array_equal(x[name], y[name], equal_nan=True), name


@pytest.fixture(scope="module")
def env():
    return HardMaze(**JOB.environment.options)


@pytest.fixture(scope="module")
def straight(tmp_path_factory, env):
    path = tmp_path_factory.mktemp("straight") / "run"
    with start_run(JOB, env, path) as run:
        assert run.execute(InProcessPool(env))
    return path


def test_a_run_stopped_and_resumed_is_the_run_done_at_once(straight, env, tmp_path):
    path = tmp_path / "split"
    with start_run(JOB, env, path) as run:
        # stopped after the first training, with frames in the buffer since
        assert not run.execute(InProcessPool(env), generations=3)
    with resume_run(path) as run:
        assert run.started_at == 3
        assert run.execute(InProcessPool(env))
    assert_same_run(straight, path)


def test_should_stop_is_asked_between_generations(env, tmp_path):
    asked = []
    with start_run(JOB, env, tmp_path / "r") as run:
        finished = run.execute(
            InProcessPool(env), should_stop=lambda: asked.append(1) or len(asked) > 2
        )
        assert not finished and run.state.generation == 2
    with Store.open(tmp_path / "r") as store:
        assert store.generations_done == 2


def test_a_finished_run_is_complete_and_can_be_extended(straight, env, tmp_path):
    with pytest.raises(RunComplete, match=r"complete \(4 generations\)"):
        resume_run(straight)
    with pytest.raises(RunError, match="the run already has 4") as caught:
        resume_run(straight, generations=3)
    assert caught.value.code == 2


def test_an_existing_store_is_refused_without_force(straight, env):
    with pytest.raises(RunError) as caught:
        start_run(JOB, env, straight)
    assert caught.value.code == 2 and str(straight) in caught.value.message


def test_a_store_stopped_before_its_first_checkpoint_begins_again(env, tmp_path):
    path = tmp_path / "r"
    start_run(JOB, env, path).close()
    (path / "checkpoint" / "state.npz").unlink()
    with resume_run(path) as run:
        assert run.restarted and run.started_at == 0
        run.execute(InProcessPool(env), generations=1)


def test_a_failed_write_is_an_abrupt_error_of_code_1(env, tmp_path, monkeypatch):
    def full(self, record):
        raise OSError(errno.ENOSPC, "No space left on device")

    with start_run(JOB, env, tmp_path / "r") as run:
        monkeypatch.setattr(Store, "_append", full)
        with pytest.raises(RunError) as caught:
            run.execute(InProcessPool(env))
    assert caught.value.code == 1 and caught.value.abrupt
    assert "No space left on device" in caught.value.message
    assert f"taxons resume {tmp_path / 'r'}" in caught.value.message


def test_a_failed_pool_is_an_error_of_code_1_naming_resume(env, tmp_path):
    class Failing(InProcessPool):
        def evaluate(self, params):
            raise PoolError("chunk 0 failed 3 times")

    with start_run(JOB, env, tmp_path / "r") as run, pytest.raises(RunError) as caught:
        run.execute(Failing(env))
    assert caught.value.code == 1 and not caught.value.abrupt
    assert (
        "chunk 0 failed 3 times" in caught.value.message and "taxons resume" in caught.value.message
    )


def test_validate_turns_a_bad_option_into_one_run_error():
    job = parse_job(TINY_JOB.replace("steps = 100", "steps = 100\ndraw_radius = -1.0"))
    with pytest.raises(RunError, match="draw_radius must be positive") as caught:
        validate(job, "tiny.toml")
    assert caught.value.code == 2


def test_execute_refuses_a_budget_beyond_the_job_s(env, tmp_path):
    with start_run(JOB, env, tmp_path / "r") as run, pytest.raises(ValueError, match="budget of 4"):
        run.execute(InProcessPool(env), generations=5)


def test_the_cli_the_store_and_a_campaign_import_no_torch():
    # torch takes seconds to import: commands that run no search (status, errors, a
    # campaign's parent) must not pay it, and every test that starts the CLI pays it twice
    probe = (
        "import sys, taxons.cli, taxons.run.scheduler, taxons.run.session, taxons.io.store, "
        "taxons.io.checkpoint; "
        "sys.exit(sorted({'torch', 'rerun', 'mujoco', 'pybullet'} & set(sys.modules)) or 0)"
    )
    result = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr


@pytest.mark.slow
def test_the_manuals_run_session_example_runs_a_recorded_store(tmp_path, monkeypatch, capsys):
    from taxons.io.store import Store
    from tests.conftest import ROOT

    blocks = (ROOT / "docs" / "usage.md").read_text().split("```python\n")
    example = next(b.split("```")[0] for b in blocks if "run_session(" in b)
    (tmp_path / "jobs").symlink_to(ROOT / "jobs")
    monkeypatch.chdir(tmp_path)
    exec(compile(example, "docs/usage.md", "exec"), {})
    lines = capsys.readouterr().out.split("\n")
    assert lines[0] == "0" and lines[-2].startswith("True ")
    with Store.open(tmp_path / "store" / "from-script") as store:
        assert store.summary()["generation"] == store.job.generations
    assert (tmp_path / "store" / "from-script" / "run.rrd").exists()


GUARDED = parse_job(TINY_JOB.replace("[autoencoder]\n", "[autoencoder]\ndivergence_guard = 1.0\n"))


def test_the_divergence_guard_leaves_a_run_in_which_no_training_diverges_as_it_was(
    straight, env, tmp_path
):
    with start_run(GUARDED, env, tmp_path / "guarded") as run:
        assert run.execute(InProcessPool(env))
        assert run.state.autoencoder.trainings == 2 and run.state.autoencoder.undone_trainings == []
    assert_same_run(straight, tmp_path / "guarded")


def test_a_training_the_guard_undoes_leaves_the_network_and_codes_as_before_and_resumes(
    env, tmp_path
):
    import copy

    import torch

    path, reports = tmp_path / "thrown", []
    job = GUARDED.with_overrides(generations=6)
    with start_run(job, env, path) as run:
        assert not run.execute(InProcessPool(env), generations=2)  # the first training kept
        ae = run.state.autoencoder
        for group in ae.optimizer.param_groups:
            group["lr"] = 1e3  # the second training diverges
        before = copy.deepcopy(ae.net.state_dict())
        assert not run.execute(InProcessPool(env), on_generation=reports.append, generations=4)
        assert [r.ae_undone for r in reports] == [False, True]
        assert ae.undone_trainings == [1] and ae.trainings == 2
        assert all(torch.equal(before[k], v) for k, v in ae.net.state_dict().items())
    with Store.open(path) as store:
        latents, frames = store.archive()["latents"], store.archive()["frames"]
        loss = store.history()["ae_loss"]
    # the history keeps what the undone training reached; the codes are the kept network's
    assert not loss[3] <= 1.5 * loss[1]  # (NaN here)
    np.testing.assert_allclose(latents, ae.encode(frames), rtol=1e-6, atol=1e-6)
    with resume_run(path) as run:
        ae = run.state.autoencoder
        assert ae.undone_trainings == [1]
        for group in ae.optimizer.param_groups:
            group["lr"] = 1e-3
        assert run.execute(InProcessPool(env))
        assert ae.trainings == 3 and ae.undone_trainings == [1]
