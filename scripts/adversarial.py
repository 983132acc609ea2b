"""An adversarial run against the store and the pool, for the tallies of a reliability review.

    .venv/bin/python scripts/adversarial.py [--kills 4] [--worker-kills 2] [--seed 0] [--out DIR]

For each environment's smoke job (maze, ant, kuka) it runs the job once uninterrupted (the
reference), then

- ``--kills`` times: starts it, SIGKILLs the main process at a random moment (drawn with
  ``--seed``), resumes (killing again if drawn) until it finishes, and compares the archive and
  history with the reference's;
- ``--worker-kills`` times: SIGKILLs one evaluator process at a random moment of a run that
  then goes on by itself, and compares the same way;

and then tries a list of bad inputs (damaged stores, impossible job values and options) and
checks that each gives one ``taxons: error:`` line, a non-zero exit, and leaves the store (or
the absence of one) as it was; then issue 59's (a full disk on a small tmpfs, root only;
flipped stored attributes; crafted checkpoints without their digest; damaged and crafted run
digests; unbounded job values, arguments and campaign files; a stored ``module:Class``; a
start into a user's directory; a FIFO for an archive), tallied per category. Prints one line
per trial and a tally per environment. The tests cover each of these cases once; this runs
them many times, at moments no test picks.
"""

from __future__ import annotations

import argparse
import os
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import h5py
import numpy as np

ROOT = Path(__file__).resolve().parent.parent
JOBS = {"maze": "maze-smoke", "ant": "ant-smoke", "kuka": "kuka-smoke"}
EXACT = ("params", "frames", "positions", "generation", "score", "metric")
HISTORY = ("generation", "coverage", "archive_size", "metric", "evaluations", "ae_loss")


def taxons(*args, **kwargs) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "taxons.cli", *map(str, args)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=ROOT,
        **kwargs,
    )


def finish(*args) -> subprocess.CompletedProcess:
    proc = taxons(*args)
    out, err = proc.communicate(timeout=1800)
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err)


def same_run(store: Path, reference: Path) -> str | None:
    """None when the two stores hold the same run, else what differs."""
    with h5py.File(store / "archive.h5") as a, h5py.File(reference / "archive.h5") as b:
        for name in EXACT:
            if not np.array_equal(a[f"archive/{name}"][()], b[f"archive/{name}"][()]):
                return f"archive/{name}"
        if not np.allclose(a["archive/latents"][()], b["archive/latents"][()], rtol=0, atol=1e-6):
            return "archive/latents"
        for name in HISTORY:
            x, y = a[f"history/{name}"][()], b[f"history/{name}"][()]
            if not np.array_equal(x, y, equal_nan=True):
                return f"history/{name}"
    return None


def children(pid: int) -> list[int]:
    try:
        out = subprocess.run(["pgrep", "-P", str(pid)], capture_output=True, text=True).stdout
    except FileNotFoundError:
        return []
    return [int(p) for p in out.split()]


def kill_main(job: Path, store: Path, rng: random.Random, workers: int) -> tuple[int, str]:
    """Kills the run at random moments until it finishes; returns (kills, last stderr)."""
    kills = 0
    args = ["start", job, "--store", store, "--quiet", "--workers", workers]
    while True:
        proc = taxons(*args)
        if kills < 3 and rng.random() < 0.8:
            time.sleep(rng.uniform(1.0, 12.0))
            if proc.poll() is None:
                proc.send_signal(signal.SIGKILL)
                kills += 1
        _, err = proc.communicate(timeout=1800)
        if proc.returncode == 0:
            return kills, err
        if proc.returncode not in (-signal.SIGKILL, 0):
            return kills, f"exit {proc.returncode}: {err.strip()[-300:]}"
        # killed before the store was made: there is nothing to resume, so start again
        made = (store / "archive.h5").exists()
        args = ["resume", store, "--quiet", "--workers", workers] if made else args


def kill_worker(job: Path, store: Path, rng: random.Random) -> tuple[bool, str]:
    proc = taxons("start", job, "--store", store, "--quiet", "--workers", 2)
    time.sleep(rng.uniform(2.0, 10.0))
    killed = False
    for pid in children(proc.pid):
        try:
            cmd = Path(f"/proc/{pid}/cmdline").read_bytes()
        except OSError:
            continue
        if b"spawn_main" in cmd or b"multiprocessing" in cmd:
            os.kill(pid, signal.SIGKILL)
            killed = True
            break
    _, err = proc.communicate(timeout=1800)
    return killed, "" if proc.returncode == 0 else f"exit {proc.returncode}: {err.strip()[-300:]}"


def snapshot(path: Path) -> dict[str, bytes] | None:
    if not path.exists():
        return None
    return {
        str(p.relative_to(path)): p.read_bytes()
        for p in sorted(path.rglob("*"))
        if p.is_file() and p.name != "lock"
    }


def bad_inputs(reference: Path, job: Path, tmp: Path) -> list[tuple[str, bool, str]]:
    """(case, clear and harmless, detail) for each bad input tried on a copy of a store."""

    def flip_chunk(store: Path, dataset: str, mask: int = 0x40) -> None:
        with h5py.File(store / "archive.h5", "r") as f:
            offset = f[dataset].id.get_chunk_info(0).byte_offset
        with open(store / "archive.h5", "r+b") as f:
            f.seek(offset + 64)
            data = bytes(b ^ mask for b in f.read(64))
            f.seek(offset + 64)
            f.write(data)

    def flip_header(store: Path) -> None:
        with h5py.File(store / "archive.h5", "r") as f:
            address = h5py.h5o.get_info(f["archive/params"].id).addr
        with open(store / "archive.h5", "r+b") as f:
            f.seek(address + 20)
            data = bytes(b ^ 0xFF for b in f.read(4))
            f.seek(address + 20)
            f.write(data)

    def half(path: Path) -> None:
        os.truncate(path, path.stat().st_size // 2)

    def flip_byte(path: Path) -> None:
        data = bytearray(path.read_bytes())
        data[len(data) // 2] ^= 0x01
        path.write_bytes(bytes(data))

    damages = {
        "truncated archive.h5": lambda s: half(s / "archive.h5"),
        "zeroed superblock": lambda s: (s / "archive.h5").write_bytes(
            b"\0" * 64 + (s / "archive.h5").read_bytes()[64:]
        ),
        "truncated checkpoint": lambda s: half(s / "checkpoint" / "state.npz"),
        "garbage checkpoint": lambda s: (s / "checkpoint" / "state.npz").write_bytes(b"garbage"),
        "flipped object header": flip_header,
        "flipped params bit": lambda s: flip_chunk(s, "archive/params"),
        "flipped frames": lambda s: flip_chunk(s, "archive/frames"),
        "flipped buffer": lambda s: flip_chunk(s, "buffer/frames"),
        "flipped history": lambda s: flip_chunk(s, "history/coverage"),
        "flipped autoencoder byte": lambda s: flip_byte(next((s / "checkpoint").glob("*.pt"))),
        "flipped state byte": lambda s: flip_byte(s / "checkpoint" / "state.npz"),
    }
    results = []
    for name, damage in damages.items():
        store = tmp / f"bad-{len(results)}"
        shutil.copytree(reference, store)
        damage(store)
        before = snapshot(store)
        commands = [["resume", store, "--generations", 20, "--quiet"], ["verify", store]]
        if "checkpoint" in name or "autoencoder" in name or "state" in name:
            commands += [["status", store], ["reach", store, "--evaluate"]]
        for command in commands:
            r = finish(*command)
            lines = r.stderr.strip().splitlines()
            clear = r.returncode != 0 and all(
                line.startswith(("taxons: error:", "taxons: problem:", "note:")) for line in lines
            )
            results.append(
                (f"{name}: {command[0]}", clear and snapshot(store) == before, lines[-1:])
            )
    text = job.read_text()
    values = {
        "grid = 100000": text + "\n[coverage]\ngrid = 100000\n",
        "latent_dim = 10^8": text.replace("[autoencoder]", "[autoencoder]\nlatent_dim = 100000000"),
        "population = 10^7": text.replace("population = ", "population = 10000000 #"),
        'device = "cuda:9"': text.replace("[autoencoder]", '[autoencoder]\ndevice = "cuda:9"'),
        "learning_rate = nan": text.replace("[autoencoder]", "[autoencoder]\nlearning_rate = nan"),
        "population = 1": text.replace("population = ", "population = 1 #"),
        "unknown key": text + "\n[search]\nspeed = 3\n",
        "environment builtins:dict": text.replace('name = "maze"', 'name = "builtins:dict"'),
    }
    for name, body in values.items():
        bad = tmp / "bad.toml"
        bad.write_text(body)
        store = tmp / "never"
        r = finish("start", bad, "--store", store, "--quiet")
        lines = r.stderr.strip().splitlines()
        ok = r.returncode == 2 and len(lines) == 1 and lines[0].startswith("taxons: error:")
        results.append((f"job {name}", ok and not store.exists(), lines[-1:]))
    for name, args in {
        "--worker-timeout inf": ("--worker-timeout", "inf"),
        "--worker-timeout nan": ("--worker-timeout", "nan"),
        "--workers 64": ("--workers", "64"),
    }.items():
        store = tmp / "never"
        r = finish("start", job, "--store", store, "--quiet", *args)
        results.append((name, r.returncode == 2 and not store.exists(), r.stderr.strip()[-200:]))
    return results


def _one_line(r: subprocess.CompletedProcess) -> bool:
    lines = [line for line in r.stderr.strip().splitlines() if line.strip()]
    return (
        r.returncode != 0
        and "Traceback" not in r.stderr
        and len(lines) >= 1
        and all(
            line.startswith(
                ("taxons: error:", "taxons: problem:", "taxons 0", "Usage:", "Try ", "Error:")
            )
            for line in lines
        )
    )


def more_inputs(reference: Path, tmp: Path) -> list[tuple[str, str, bool, str]]:
    """(category, case, held, detail) for the cases of issue 59: a full disk, the stored
    attributes, damaged checkpoints of any format, digests, job files, command-line arguments,
    campaign files, stored module names, and a start into a user's directory."""
    from taxons.io.digest import load_run, save_digest
    from taxons.io.store import seal_attributes

    results = []

    def record(category, case, ok, r=None):
        detail = (r.stderr.strip().splitlines() or [""])[-1][:160] if r is not None else ""
        results.append((category, case, bool(ok), detail))

    def copy(name):
        store = tmp / name
        shutil.copytree(reference, store)
        return store

    # a full disk: a start that fills a small tmpfs, then two resumes on it while still full
    disk = tmp / "disk"
    disk.mkdir()
    if (
        subprocess.run(["mount", "-t", "tmpfs", "-o", "size=40m", "tmpfs", str(disk)]).returncode
        == 0
    ):
        try:
            store = disk / "s"
            r = finish(
                "start",
                ROOT / "jobs" / "maze-smoke.toml",
                "--store",
                store,
                "--quiet",
                "--workers",
                1,
                "--generations",
                40,
            )
            record("disk", "start fills the disk", r.returncode == 1 and _one_line(r), r)
            before = snapshot(store)
            for k in range(2):
                r = finish("resume", store, "--quiet")
                record(
                    "disk",
                    f"resume on a full disk ({k + 1})",
                    _one_line(r) and snapshot(store) == before,
                    r,
                )
            subprocess.run(["mount", "-o", "remount,size=400m", str(disk)], check=True)
            r = finish("resume", store, "--quiet")
            record("disk", "resume once space is free", r.returncode == 0, r)
            r = finish("verify", store)
            record("disk", "verify after it", r.returncode == 0, r)
        finally:
            subprocess.run(["umount", "-l", str(disk)])
    # the stored attributes: a flipped byte in the job text and in the environment's name
    for case, old, new in (
        ("job steps 100 -> 500", b"steps = 100", b"steps = 500"),
        ("environment name", b"\x00maze\x00", b"\x00mazf\x00"),
    ):
        store = copy(f"attr-{len(results)}")
        data = (store / "archive.h5").read_bytes()
        if old not in data:
            old = b"steps = 400" if b"steps" in old else old
            new = b"steps = 500" if b"steps" in new else new
        (store / "archive.h5").write_bytes(data.replace(old, new))
        before = snapshot(store)
        for command in (
            ["verify", store],
            ["status", store],
            ["resume", store, "--quiet"],
            ["export", store, "--to", tmp / f"x-{len(results)}"],
        ):
            r = finish(*command)
            record(
                "damaged archive",
                f"{case}: {command[0]}",
                _one_line(r) and snapshot(store) == before,
                r,
            )
    # checkpoints of any format (no digest entry), crafted
    import io
    import json

    def state(store, **change):
        path = store / "checkpoint" / "state.npz"
        with np.load(path) as d:
            entries = {k: d[k] for k in d.files if k != "sha256"}
        meta = json.loads(str(entries["meta"]))
        for key, value in change.pop("meta", {}).items():
            if value is None:
                meta.pop(key, None)
            else:
                meta[key] = value
        entries["meta"] = np.array(json.dumps(meta))
        entries.update(change)
        buf = io.BytesIO()
        np.savez(buf, **entries)
        path.write_bytes(buf.getvalue())

    with np.load(reference / "checkpoint" / "state.npz") as d:
        latents, population = d["latents"], d["population"]
    crafted = {
        "NaN latents": {"latents": np.full_like(latents, np.nan)},
        "population of the wrong shape": {"population": population[:3]},
        "garbage rng state": {"meta": {"rng": {"mutation": {"state": 1}}}},
        "an extra meta key": {"meta": {"extra": 1}},
        "a missing meta key": {"meta": {"faults": None}},
        "a string generation": {"meta": {"generation": "5"}},
    }
    for case, change in crafted.items():
        store = copy(f"state-{len(results)}")
        state(store, **change)
        before = snapshot(store)
        for command in (["resume", store, "--quiet", "--generations", 20], ["verify", store]):
            r = finish(*command)
            record(
                "damaged checkpoints",
                f"{case}: {command[0]}",
                _one_line(r) and snapshot(store) == before,
                r,
            )
    # digests: a flipped byte, crafted fields
    run = load_run(reference)
    digest = tmp / "d" / run.digest_name
    digest.parent.mkdir()
    save_digest(run, digest)
    good = digest.read_bytes()

    def craft(**fields):
        with np.load(digest) as d:
            entries = dict(d)
        entries.update(fields)
        with open(digest, "wb") as f:
            np.savez(f, **entries)

    digest_cases = {
        "flipped byte 203": lambda: digest.write_bytes(
            good[:203] + bytes([good[203] ^ 1]) + good[204:]
        ),
        "seed a string": lambda: craft(seed=np.str_("zero")),
        "version a string": lambda: craft(version=np.str_("1")),
        "provenance not a list": lambda: craft(provenance=np.str_("{}")),
        "bounds of the wrong shape": lambda: craft(bounds=np.zeros(3)),
        "grid of the wrong shape": lambda: craft(grid=np.array([1, 2])),
        "positions of the wrong shape": lambda: craft(positions=np.zeros((3, 3))),
        "coverage over 100": lambda: craft(coverage=np.full(len(run.coverage), 500.0)),
        "method not its job's": lambda: craft(method=np.str_("nt")),
        "torch_threads 100000": lambda: craft(provenance=np.str_('[{"torch_threads": 100000}]')),
        "torch_threads -1": lambda: craft(provenance=np.str_('[{"torch_threads": -1}]')),
        "environment this:X": lambda: craft(environment=np.str_("this:X")),
    }
    for case, damage in digest_cases.items():
        digest.write_bytes(good)
        damage()
        for command in (
            ["report", digest, "--out", tmp / "rep"],
            ["reproduce", digest, "--store", tmp / "rp"],
        ):
            r = finish(*command)
            record(
                "digests", f"{case}: {command[0]}", _one_line(r) and not (tmp / "rp").exists(), r
            )
    # job files and command-line arguments
    text = (ROOT / "jobs" / "maze-smoke.toml").read_text()
    jobs = {
        "steps = 10**12": text.replace("steps = 400", "steps = 1000000000000"),
        'environment name ":"': text.replace('name = "maze"', 'name = ":"'),
        "environment this:X": text.replace('name = "maze"', 'name = "no_such_module_x:X"'),
    }
    for case, body in jobs.items():
        bad = tmp / "bad.toml"
        bad.write_text(body)
        r = finish("start", bad, "--store", tmp / "never", "--quiet")
        record("job files", case, _one_line(r) and not (tmp / "never").exists(), r)
    for case, args in {
        "--viewer-address garbage": (
            "start",
            ROOT / "jobs" / "maze-smoke.toml",
            "--store",
            tmp / "never",
            "--viewer-address",
            "garbage",
        ),
        "--store ''": ("start", ROOT / "jobs" / "maze-smoke.toml", "--store", ""),
        "reproduce --threads 100000": ("reproduce", digest, "--threads", 100000),
    }.items():
        r = finish(*args)
        record(
            "CLI arguments",
            case,
            r.returncode == 2 and "Traceback" not in r.stderr and not (tmp / "never").exists(),
            r,
        )
    # campaign files
    (tmp / "c").mkdir()
    (tmp / "c" / "job.toml").write_text(text)
    (tmp / "c" / "afile").write_text("x")
    campaigns = {
        "store is a file": f'jobs = ["job.toml"]\nstore = "{tmp / "c" / "afile"}"\n',
        "a job twice": 'jobs = ["job.toml", "job.toml"]\n',
        "a method twice": 'jobs = ["job.toml"]\nmethods = ["nt", "nt"]\n',
        "generations 10**10": 'jobs = ["job.toml"]\ngenerations = 10000000000\n',
        "threads_per_run 100000": 'jobs = ["job.toml"]\nthreads_per_run = 100000\n',
    }
    for case, body in campaigns.items():
        path = tmp / "c" / "camp.toml"
        path.write_text(f'name = "c"\nseeds = 1\n{body}')
        r = finish("campaign", path)
        record("campaign files", case, _one_line(r) and not (ROOT / "store" / "c").exists(), r)
    # stored module names, a start into a user's directory, a FIFO for an archive
    store = copy("module")
    marker = tmp / "imported"
    (tmp / "mods").mkdir()
    (tmp / "mods" / "evilmod.py").write_text(
        f"open({str(marker)!r}, 'w').write('x')\nclass X: pass\n"
    )
    with h5py.File(store / "archive.h5", "r+", libver="latest") as f:
        f.attrs["job"] = str(f.attrs["job"]).replace('name = "maze"', 'name = "evilmod:X"')
        seal_attributes(f)
    env = {**os.environ, "PYTHONPATH": f"{tmp / 'mods'}:{ROOT}"}
    for command in (
        ["resume", store],
        ["export", store, "--to", tmp / "ex"],
        ["replay", store, "0"],
    ):
        proc = taxons(*command, env=env)
        _, err = proc.communicate(timeout=600)
        r = subprocess.CompletedProcess(proc.args, proc.returncode, "", err)
        record(
            "stored data",
            f"module:Class in a store: {command[0]}",
            _one_line(r) and not marker.exists(),
            r,
        )
    user = tmp / "user"
    (user / "checkpoint").mkdir(parents=True)
    (user / "checkpoint" / "notes.txt").write_text("mine")
    for force in ([], ["--force"]):
        r = finish("start", ROOT / "jobs" / "maze-smoke.toml", "--store", user, "--quiet", *force)
        record(
            "stored data",
            f"start into a user's directory {force}",
            _one_line(r) and (user / "checkpoint" / "notes.txt").exists(),
            r,
        )
    fifo = tmp / "fifo"
    fifo.mkdir()
    os.mkfifo(fifo / "archive.h5")
    for command in ("status", "export", "resume"):
        try:
            r = subprocess.run(
                [sys.executable, "-m", "taxons.cli", command, str(fifo)]
                + (["--to", str(tmp / "fx")] if command == "export" else []),
                capture_output=True,
                text=True,
                timeout=60,
                cwd=ROOT,
            )
            record("view and files", f"FIFO archive.h5: {command}", _one_line(r), r)
        except subprocess.TimeoutExpired:
            record("view and files", f"FIFO archive.h5: {command}", False)
    return results


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--kills", type=int, default=4)
    parser.add_argument("--worker-kills", type=int, default=2)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--envs", default="maze,ant,kuka")
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    rng = random.Random(args.seed)
    tmp = Path(tempfile.mkdtemp(dir=args.out))
    tally = {}
    try:
        for env in args.envs.split(","):
            job = ROOT / "jobs" / f"{JOBS[env]}.toml"
            reference = tmp / f"{env}-ref"
            r = finish("start", job, "--store", reference, "--quiet", "--workers", 2)
            assert r.returncode == 0, r.stderr
            same = 0
            for trial in range(args.kills):
                store = tmp / f"{env}-kill-{trial}"
                kills, err = kill_main(job, store, rng, workers=1 + trial % 2)
                diff = None if err.startswith("exit") else same_run(store, reference)
                ok = not err.startswith("exit") and diff is None
                same += ok
                print(f"{env} main kill {trial}: {kills} kills, {'same' if ok else diff or err}")
            worker_same = 0
            for trial in range(args.worker_kills):
                store = tmp / f"{env}-worker-{trial}"
                killed, err = kill_worker(job, store, rng)
                diff = err or same_run(store, reference)
                worker_same += diff is None
                print(f"{env} worker kill {trial}: killed={killed}, {diff or 'same'}")
            tally[env] = (same, args.kills, worker_same, args.worker_kills)
        results = bad_inputs(
            tmp / f"{args.envs.split(',')[0]}-ref", ROOT / "jobs" / "maze-smoke.toml", tmp
        )
        for case, ok, detail in results:
            print(f"bad input {case}: {'clear, untouched' if ok else 'FAILED'} {detail}")
        more = more_inputs(tmp / f"{args.envs.split(',')[0]}-ref", tmp)
        for category, case, ok, detail in more:
            print(f"{category}: {case}: {'held' if ok else 'FAILED'} {detail}")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    for env, (s, k, ws, wk) in tally.items():
        print(
            f"{env}: {s}/{k} main-process kill trials resumed identically, {ws}/{wk} worker kills"
        )
    good = sum(ok for _, ok, _ in results)
    print(f"bad inputs: {good}/{len(results)} gave a clear error and left everything as it was")
    categories: dict[str, list[bool]] = {}
    for category, _, ok, _ in more:
        categories.setdefault(category, []).append(ok)
    for category, oks in categories.items():
        print(f"{category}: {sum(oks)}/{len(oks)} held")


if __name__ == "__main__":
    main()
