import math
import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("gymnasium")

from taxons.core.coverage import coverage  # noqa: E402
from taxons.envs.gym import GymEnvironment  # noqa: E402

REACHER = {"id": "Reacher-v5", "make": {"width": 64, "height": 64}, "steps": 20}


def fingertip(env) -> tuple[float, float]:
    """A ground-truth function as a user writes one: it gets the unwrapped environment."""
    x, y, _ = env.get_body_com("fingertip")
    return x, y


def test_policy_sizes_follow_the_spaces():
    linear = GymEnvironment(**REACHER)
    assert linear.spec.param_count == (10 + 1) * 2
    mlp = GymEnvironment(**REACHER, policy="mlp", hidden=8)
    assert mlp.spec.param_count == (10 + 1) * 8 + (8 + 1) * 2
    # a discrete action space: the largest output picks the action
    cartpole = GymEnvironment(id="CartPole-v1")
    assert cartpole.spec.param_count == (4 + 1) * 2
    params = np.zeros(cartpole.spec.param_count)
    params[8:] = [0.0, 1.0]  # biases: output 1 wins whatever the observation
    assert cartpole.act(params, np.ones(4)) == 1


def test_actions_fill_the_box():
    env = GymEnvironment(**REACHER)
    params = np.zeros(env.spec.param_count)
    params[20:] = [100.0, -100.0]  # saturated biases
    assert np.allclose(env.act(params, np.zeros(10)), [1.0, -1.0])


def test_episodes_replay_exactly_and_positions_come_from_the_user(tmp_path):
    by_body = GymEnvironment(
        **REACHER, position="body:fingertip", bounds=[[-0.22, 0.22], [-0.22, 0.22]]
    )
    by_function = GymEnvironment(
        **REACHER, position="tests.envs.gym_test:fingertip", bounds=[[-0.22, 0.22], [-0.22, 0.22]]
    )
    params = by_body.initial_params(np.random.default_rng(0), 5)
    first = by_body.evaluate(params)
    assert first.frames.shape == (5, 64, 64, 3) and first.frames.dtype == np.uint8
    # a fresh environment's first episode too: its renderer is new
    again = by_function.evaluate(params[::-1])
    assert np.array_equal(again.frames, first.frames[::-1])
    assert np.allclose(again.positions, first.positions[::-1])
    assert len(np.unique(first.positions.round(4), axis=0)) == 5
    assert np.all(np.linalg.norm(first.positions, axis=1) <= 0.22)


def test_frames_of_another_size_are_resized():
    env = GymEnvironment(id="Reacher-v5", make={"width": 128, "height": 96}, steps=5)
    outcome = env.evaluate(env.initial_params(np.random.default_rng(1), 2))
    assert outcome.frames.shape == (2, 64, 64, 3)


def test_without_ground_truth_there_is_no_coverage():
    env = GymEnvironment(**REACHER)
    assert env.spec.bounds is None
    outcome = env.evaluate(env.initial_params(np.random.default_rng(2), 3))
    assert np.isnan(outcome.positions).all()
    assert math.isnan(coverage(outcome.positions, env.spec.bounds))


@pytest.mark.parametrize(
    "options, message",
    [
        ({"id": "NoSuchEnv-v0"}, "environment.id 'NoSuchEnv-v0'"),
        ({**REACHER, "policy": "cnn"}, "environment.policy"),
        ({**REACHER, "position": "body:fingertip"}, "go together"),
        ({**REACHER, "position": "fingertip", "bounds": [[0, 1], [0, 1]]}, "body:NAME"),
        ({**REACHER, "position": "body:x", "bounds": [[1, 0], [0, 1]]}, "bounds"),
    ],
)
def test_bad_options_are_named(options, message):
    with pytest.raises(ValueError, match=message):
        GymEnvironment(**options)


@pytest.mark.slow
def test_cli_runs_a_gymnasium_job_and_says_when_there_is_no_coverage(tmp_path):
    job = tmp_path / "reacher.toml"
    job.write_text(
        'name = "reacher"\ngenerations = 4\n[search]\npopulation = 10\n'
        "[autoencoder]\ntrain_interval = 2\nepochs = 1\nbatch_size = 16\n"
        '[environment]\nname = "gym"\nid = "Reacher-v5"\nsteps = 10\n'
        "make = { width = 64, height = 64 }\n"
    )
    store = tmp_path / "store"
    taxons = [sys.executable, "-m", "taxons.cli"]
    run = subprocess.run(
        [*taxons, "start", str(job), "--store", str(store), "--workers", "2", "--quiet"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert run.returncode == 0, run.stderr
    assert "reports no coverage" in run.stderr
    assert "coverage n/a" in run.stdout
    status = subprocess.run(
        [*taxons, "status", str(store), "--json"], capture_output=True, text=True, timeout=60
    )
    assert '"coverage": null' in status.stdout
