"""What the rerun recording costs a generation: the maze at the paper's settings (population
100, 2000 steps, autoencoder trained every 30 generations), evaluated in this process, with
each generation's ``Recorder.log`` timed beside the generation itself.

    .venv/bin/python -m benchmarks.recording_overhead [--generations 40]

Prints the median generation time, the median logging time of scalar-only generations and of
the generations that also log the archive, frames and projections (every 10th), and the
total logging time as a share of the total generation time.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from taxons.core.job import load_job
from taxons.envs.maze import HardMaze
from taxons.io.recording import Recorder
from taxons.run.pool import InProcessPool
from taxons.run.session import start_run

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--generations", type=int, default=40)
    args = parser.parse_args()
    job = load_job(ROOT / "jobs" / "maze.toml").with_overrides(generations=args.generations)
    env = HardMaze(**job.environment.options)
    steps, logs = [], []
    with (
        tempfile.TemporaryDirectory() as tmp,
        start_run(job, env, Path(tmp) / "s") as run,
    ):
        recorder = Recorder(
            store=run.path,
            run_id=run.store.run_id,
            environment="maze",
            bounds=env.spec.bounds,
            grid=job.coverage.grid,
            reconstruct=run.state.autoencoder.reconstruct,
        )
        since = [time.perf_counter()]

        def log(report) -> None:
            # a generation's time: from the end of the last log to this call
            t1 = time.perf_counter()
            recorder.log(report, run.state.archive, last=report.generation + 1 == job.generations)
            t2 = time.perf_counter()
            steps.append(t1 - since[0])
            logs.append(t2 - t1)
            since[0] = t2

        run.execute(InProcessPool(env), on_generation=log)
        recorder.close()
        size = recorder.path.stat().st_size
    steps, logs = np.array(steps), np.array(logs)
    trained = np.array([(g + 1) % job.autoencoder.train_interval == 0 for g in range(len(steps))])
    heavy = np.array([g % recorder.every == 0 or g == len(steps) - 1 for g in range(len(steps))])
    plain = ~trained
    print(f"maze, {args.generations} generations, recording {size / 1e6:.1f} MB")
    print(f"median generation without training: {np.median(steps[plain]) * 1e3:.1f} ms")
    print(
        f"median log, scalars only: {np.median(logs[~heavy]) * 1e3:.2f} ms "
        f"({np.median(logs[~heavy]) / np.median(steps[plain]):.2%} of a generation)"
    )
    print(
        f"median log, with archive and frames (every {recorder.every}th): "
        f"{np.median(logs[heavy]) * 1e3:.2f} ms "
        f"({np.median(logs[heavy]) / np.median(steps[plain]):.2%} of a generation)"
    )
    print(
        f"total logging / total generation time: {logs.sum() / steps.sum():.2%} "
        f"(without training generations: {logs[plain].sum() / steps[plain].sum():.2%})"
    )


if __name__ == "__main__":
    main()
