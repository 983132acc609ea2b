"""Campaign throughput, the local backend against Ray on this machine's cores, in one process.

    .venv/bin/python -m benchmarks.campaign_backends [--generations 12 60]

For each budget, the same campaign (the maze smoke job, taxons and ns, seeds 0 and 1: four
runs of one worker and one torch thread, two at once) runs first with the local backend (child
processes), then on a Ray instance started here with as many CPUs as the machine has (one
actor per run, the code path of a cluster). The stores are checked equal run for run; the
ratio of the wall times is what Ray's scheduling and per-run start-up cost. A short budget
shows the start-up cost per run; a longer one, how fast it fades against the runs' own work.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

from taxons.io.store import ARCHIVE_FIELDS, ARCHIVE_FILE, Store  # noqa: E402
from taxons.run.campaign import load_campaign  # noqa: E402
from taxons.run.ray_campaign import run_campaign_on_ray  # noqa: E402
from taxons.run.scheduler import run_campaign  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent


def digest(root: Path) -> dict[str, str]:
    out = {}
    for archive in sorted(root.rglob(ARCHIVE_FILE)):
        with Store.open(archive.parent) as store:
            rows = store.archive()
        h = hashlib.sha256()
        for name in ARCHIVE_FIELDS:
            h.update(rows[name].tobytes())
        out[str(archive.parent.relative_to(root))] = h.hexdigest()
    return out


def campaign(directory: Path, backend: str, generations: int) -> Path:
    path = directory / f"{backend}.toml"
    path.write_text(
        f'name = "bench"\njobs = ["{ROOT / "jobs" / "maze-smoke.toml"}"]\n'
        f'methods = ["taxons", "ns"]\nseeds = 2\ngenerations = {generations}\n'
        f"workers_per_run = 1\nthreads_per_run = 1\nparallel = 2\n"
        f'backend = "{backend}"\nstore = "{directory / backend}"\n'
    )
    return path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--generations", type=int, nargs="+", default=[12, 60])
    args = parser.parse_args()
    import ray

    ray.init(num_cpus=os.cpu_count(), include_dashboard=False, log_to_driver=False)
    quiet = lambda line: None  # noqa: E731
    print(f"maze smoke job, taxons and ns x seeds 0-1 (4 runs), 2 at once, {os.cpu_count()} cores")
    print("generations  local (s)  Ray (s)  runs/h local  runs/h Ray  Ray / local  same stores")
    try:
        for generations in args.generations:
            with tempfile.TemporaryDirectory() as tmp:
                tmp = Path(tmp)
                walls = {}
                for backend in ("local", "ray"):
                    plan = load_campaign(campaign(tmp, backend, generations))
                    start = time.perf_counter()
                    run = run_campaign if backend == "local" else run_campaign_on_ray
                    result = run(plan, echo=quiet)
                    walls[backend] = time.perf_counter() - start
                    assert len(result.finished) == 4 and not result.failed, (backend, result)
                same = digest(tmp / "local") == digest(tmp / "ray")
                local, on_ray = walls["local"], walls["ray"]
                print(
                    f"{generations:11d}  {local:9.1f}  {on_ray:7.1f}  {4 * 3600 / local:12.0f}  "
                    f"{4 * 3600 / on_ray:10.0f}  {local / on_ray:11.2f}  {same}"
                )
    finally:
        ray.shutdown()


if __name__ == "__main__":
    main()
