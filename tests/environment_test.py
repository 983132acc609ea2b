import os
import re
import subprocess
import sys

import numpy as np
import pytest

from taxons.environment import (
    UnknownEnvironmentError,
    make_environment,
    registered_environments,
)
from tests.conftest import ROOT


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
