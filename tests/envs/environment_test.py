import importlib.util
import os
import re
import subprocess
import sys

import numpy as np
import pytest

from taxons.envs.registry import UnknownEnvironmentError, make_environment, registered_environments
from tests.conftest import ROOT

REACHER = {
    "id": "Reacher-v5",
    "policy": "linear",
    "position": "body:fingertip",
    "bounds": [[-0.22, 0.22], [-0.22, 0.22]],
    "make": {"width": 64, "height": 64},
}


def test_registered_environments_build():
    assert {"maze", "ant", "kuka", "gym"} <= set(registered_environments())
    for name in ("maze", "ant", "kuka"):
        env = make_environment(name)
        assert env.spec.name == name
        params = env.initial_params(np.random.default_rng(0), 3)
        assert params.shape == (3, env.spec.param_count) and params.dtype == np.float32
        assert np.abs(params).max() <= env.spec.param_limit


def test_unknown_environment_is_named():
    with pytest.raises(UnknownEnvironmentError, match="'moon'"):
        make_environment("moon")


def _docs_example() -> str:
    text = (ROOT / "docs" / "environments.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    return next(b for b in blocks if "class Point" in b)


@pytest.mark.slow
def test_the_documented_example_environment_runs_a_search(tmp_path):
    (tmp_path / "my_envs.py").write_text(_docs_example())
    job = tmp_path / "point.toml"
    job.write_text(
        'name = "point"\ngenerations = 4\n[search]\npopulation = 20\n'
        "[autoencoder]\ntrain_interval = 2\nepochs = 1\nbatch_size = 16\n"
        '[environment]\nname = "my_envs:Point"\nsize = 4\n'
    )
    env = {**os.environ, "PYTHONPATH": f"{tmp_path}{os.pathsep}{ROOT}"}
    run = subprocess.run(
        [sys.executable, "-m", "taxons.cli", "start", str(job), "--store", str(tmp_path / "s")]
        + ["--workers", "2", "--quiet"],
        capture_output=True,
        text=True,
        timeout=300,
        env=env,
    )
    assert run.returncode == 0, run.stderr
    coverage = float(re.search(r"coverage ([\d.]+)%", run.stdout).group(1))
    assert coverage > 0


@pytest.mark.parametrize(
    "name, options, count",
    # with kuka's old restoreState start, this draw (seed 1) at 200 control steps had 8 of its
    # 80 policies up to 1.1e-6 m off when run in the reverse order
    [
        ("maze", {}, 80),
        ("ant", {"steps": 100}, 64),
        ("kuka", {"steps": 200}, 80),
        pytest.param(
            "gym",
            REACHER,
            64,
            marks=pytest.mark.skipif(
                importlib.util.find_spec("gymnasium") is None, reason="gymnasium not installed"
            ),
        ),
    ],
)
@pytest.mark.slow
def test_an_episode_does_not_depend_on_the_episodes_before_it(name, options, count):
    # archived-style policies: random ones and mutants of them, as a search's archive holds
    env = make_environment(name, options)
    rng = np.random.default_rng(1)
    parents = env.initial_params(rng, count // 2)
    mutants = parents + rng.normal(0, 0.05, parents.shape) * (rng.random(parents.shape) < 0.2)
    limit = env.spec.param_limit
    params = np.concatenate([parents, np.clip(mutants, -limit, limit)]).astype(np.float32)
    forward = env.evaluate(params)
    fresh = make_environment(name, options)
    backward = fresh.evaluate(params[::-1])
    for e in (env, fresh):
        getattr(e, "close", lambda: None)()
    assert np.array_equal(forward.positions, backward.positions[::-1])
    assert np.array_equal(forward.frames, backward.frames[::-1])


def test_environments_declare_their_extras_and_the_tools_ask_for_them():
    from taxons.envs.extras import ground_truth_axes, obstacle_map, reachable
    from taxons.envs.maze import ROBOT_RADIUS, distance_to_walls, wall_mask

    assert ground_truth_axes("maze") == ("world units", True)
    assert ground_truth_axes("ant") == ("m", False) == ground_truth_axes("kuka")
    # an environment this machine cannot load still reports, without its extras
    assert ground_truth_axes("no_such_module:Env") == ("ground-truth units", False)
    assert np.array_equal(obstacle_map("maze", 50), wall_mask(50))
    assert obstacle_map("ant", 50) is None and obstacle_map("no_such_module:Env", 50) is None
    points = np.array([[300.0, 300.0], [0.0, 0.0], [100.0, 550.0]])
    assert np.array_equal(reachable("maze", points), distance_to_walls(points) > ROBOT_RADIUS)
    assert reachable("ant", points).all()


def test_the_ant_and_the_kuka_draw_their_arena_from_above_where_their_start_is():
    from taxons.envs.extras import arena_picture, start_position
    from taxons.envs.registry import make_environment

    assert arena_picture("maze", 100) is None  # its walls are its picture (obstacle_map)
    # the torso (blue) and the cube (red) over their starts, rows along y from the bounds'
    # first y: what the recording lays over the bounds
    for name, colour, metres in (("ant", 2, 0.5), ("kuka", 0, 0.1)):
        picture = arena_picture(name, 200)
        (x0, x1), (y0, y1) = make_environment(name, {}).spec.bounds
        assert picture.dtype == np.uint8 and picture.shape[1] == 200
        assert picture.shape[0] == round(200 * (y1 - y0) / (x1 - x0))
        others = [c for c in range(3) if c != colour]
        mask = (picture[..., colour] > 150) & (picture[..., others].max(axis=2) < 90)
        rows, columns = np.nonzero(mask)
        x = x0 + (columns.mean() + 0.5) / picture.shape[1] * (x1 - x0)
        y = y0 + (rows.mean() + 0.5) / picture.shape[0] * (y1 - y0)
        assert np.allclose((x, y), start_position(name), atol=0.02), name
        # the torso's 0.5 m and the cube's 0.1 m wide, at 200 pixels over x1 - x0
        assert abs(np.ptp(columns) + 1 - metres * 200 / (x1 - x0)) <= 3, name


class ShadedArena:
    """An environment of a user's whose arena picture needs an option with no default."""

    def __init__(self, *, shade: int):
        from taxons.envs.environment import EnvironmentSpec

        self.shade = shade
        self.spec = EnvironmentSpec(
            name="shaded",
            param_count=2,
            bounds=np.array([[0.0, 1.0], [0.0, 1.0]]),
            param_limit=1.0,
        )

    def arena_picture(self, size: int) -> np.ndarray:
        return np.full((size, size, 3), self.shade, np.uint8)


def test_the_arena_picture_is_drawn_with_the_jobs_options(monkeypatch):
    from taxons.envs.extras import arena_picture
    from taxons.io import recording
    from taxons.io.recording import world

    name = "tests.envs.environment_test:ShadedArena"
    # the figures read names from stores: a module is imported where its user allowed it
    assert arena_picture(name, 4, {"shade": 7}) is None
    monkeypatch.setenv("TAXONS_ALLOW_MODULES", "tests.envs.environment_test")
    assert (arena_picture(name, 4, {"shade": 7}) == 7).all()
    with pytest.raises(TypeError, match="shade"):
        arena_picture(name, 4)
    # the recording asks for its picture with the options it was given
    asked = []
    monkeypatch.setattr(
        world, "arena_picture", lambda *args: asked.append(args) or arena_picture(*args)
    )

    class Stream:
        def log(self, path, entity, static=False):
            pass

    rr = recording.import_rerun()
    recording.log_world(
        Stream(), rr, name, np.array([[0.0, 1.0], [0.0, 1.0]]), options={"shade": 9}
    )
    assert asked == [(name, 500, {"shade": 9})]
