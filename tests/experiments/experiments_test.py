"""Every research diagnostic runs: it imports and answers ``--help`` (their measurements
need finished stores, which a test does not have)."""

import subprocess
import sys

from tests.conftest import ROOT

MODULES = sorted(p.stem for p in (ROOT / "experiments").glob("*.py") if p.stem != "__init__")

SCRIPT = """
import runpy, sys
failed = []
for name in sys.argv[1:]:
    sys.argv = [name, "--help"]
    try:
        runpy.run_module(f"experiments.{name}", run_name="__main__")
        failed.append(f"{name}: --help did not exit")
    except SystemExit as exc:
        if exc.code not in (0, None):
            failed.append(f"{name}: exit {exc.code}")
sys.stderr.write("".join(f"FAILED {f}\\n" for f in failed))
"""


def test_every_experiment_imports_and_answers_help():
    assert len(MODULES) >= 10
    done = subprocess.run(
        [sys.executable, "-c", SCRIPT, *MODULES],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    assert "FAILED" not in done.stderr, done.stderr
