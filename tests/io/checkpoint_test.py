"""Checkpoint files: written whole or not at all, read back exactly, refused when damaged."""

import dataclasses
import os

import numpy as np
import pytest
import torch

from taxons.core.job import parse_job
from taxons.core.search import SearchState
from taxons.envs.maze import HardMaze
from taxons.io.checkpoint import (
    STATE_FILE,
    Checkpoint,
    CheckpointError,
    MissingCheckpointError,
    atomic_write,
    checkpoint_problem,
    file_sha256,
    load_autoencoder,
    load_checkpoint,
    remove_stale_autoencoders,
    save_autoencoder,
    save_checkpoint,
)
from tests.conftest import TINY_JOB


def a_checkpoint(**changes) -> Checkpoint:
    rng = np.random.default_rng(3)
    fields = dict(
        generation=7,
        evaluations=140,
        elapsed=12.5,
        archive_size=35,
        population=rng.normal(size=(20, 42)).astype(np.float32),
        latents=rng.normal(size=(35, 10)).astype(np.float32),
        rng={"mutation": rng.bit_generator.state},
        trainings=3,
        last_training=5,
        autoencoder_file="autoencoder-3.pt",
        faults=1,
    )
    return Checkpoint(**{**fields, **changes})


def assert_same(a: Checkpoint, b: Checkpoint) -> None:
    for f in dataclasses.fields(Checkpoint):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray):
            assert x.dtype == y.dtype and np.array_equal(x, y), f.name
        else:
            assert x == y, f.name


def test_a_checkpoint_reads_back_exactly(tmp_path):
    saved = a_checkpoint()
    save_checkpoint(tmp_path, saved)
    assert_same(load_checkpoint(tmp_path), saved)
    assert not list(tmp_path.glob("*.tmp"))


def test_a_write_that_fails_leaves_the_old_file_whole(tmp_path, monkeypatch):
    save_checkpoint(tmp_path, a_checkpoint(generation=7))

    def killed(src, dst):
        raise OSError("killed before the rename")

    monkeypatch.setattr(os, "replace", killed)
    with pytest.raises(OSError):
        save_checkpoint(tmp_path, a_checkpoint(generation=8))
    monkeypatch.undo()
    assert load_checkpoint(tmp_path).generation == 7


def test_atomic_write_replaces_the_whole_file(tmp_path):
    path = tmp_path / "f"
    atomic_write(path, b"old" * 1000)
    atomic_write(path, b"new")
    assert path.read_bytes() == b"new"


@pytest.mark.parametrize(
    "damage, error, message",
    [
        (lambda p: p.unlink(), MissingCheckpointError, "no checkpoint"),
        (
            lambda p: p.write_bytes(p.read_bytes()[: p.stat().st_size // 2]),
            CheckpointError,
            "unreadable checkpoint",
        ),
        (lambda p: p.write_bytes(b"garbage"), CheckpointError, "unreadable checkpoint"),
    ],
    ids=["missing", "truncated", "garbage"],
)
def test_a_damaged_checkpoint_is_one_error_naming_the_file(tmp_path, damage, error, message):
    save_checkpoint(tmp_path, a_checkpoint())
    damage(tmp_path / STATE_FILE)
    with pytest.raises(error, match=message) as caught:
        load_checkpoint(tmp_path)
    assert str(tmp_path / STATE_FILE) in str(caught.value)


def test_another_version_is_refused(tmp_path, monkeypatch):
    import taxons.io.checkpoint as checkpoint

    monkeypatch.setattr(checkpoint, "STATE_VERSION", 99)
    save_checkpoint(tmp_path, a_checkpoint())
    monkeypatch.undo()
    with pytest.raises(CheckpointError, match="checkpoint version 99"):
        load_checkpoint(tmp_path)


def test_autoencoder_files_round_trip_and_old_ones_go(tmp_path):
    state = {"net": {"w": torch.arange(6.0)}, "trainings": 2}
    for k in (1, 2):
        name, digest = save_autoencoder(tmp_path, k, state)
        assert name == f"autoencoder-{k}.pt" and digest == file_sha256(tmp_path / name)
    (tmp_path / "autoencoder-3.pt.tmp").write_bytes(b"torn")
    loaded = load_autoencoder(tmp_path, "autoencoder-2.pt", digest)
    assert torch.equal(loaded["net"]["w"], state["net"]["w"])
    remove_stale_autoencoders(tmp_path, keep="autoencoder-2.pt")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["autoencoder-2.pt"]
    with pytest.raises(CheckpointError, match="autoencoder file is missing"):
        load_autoencoder(tmp_path, "autoencoder-1.pt")
    (tmp_path / "autoencoder-2.pt").write_bytes(b"damaged")
    with pytest.raises(CheckpointError, match="unreadable autoencoder state"):
        load_autoencoder(tmp_path, "autoencoder-2.pt")


def test_a_search_state_and_its_checkpoint_mirror_each_other():
    # every field of the state has no default: a path that forgets one fails at once
    assert all(
        f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
        for f in dataclasses.fields(SearchState)
    )
    job = parse_job(TINY_JOB)
    env = HardMaze(steps=100)
    state = SearchState.fresh(job, env.spec, env.initial_params)
    checkpoint = state.to_checkpoint(elapsed=1.0, faults=0)
    frames = np.zeros((0, 64, 64, 3), np.uint8)
    rows = {"params": state.population[:0], "frames": frames, "positions": np.zeros((0, 2))}
    back = SearchState.restored(
        job,
        checkpoint,
        autoencoder_state=state.autoencoder.state_dict(),
        archive_rows=rows,
        buffered=frames,
    )
    assert_same(back.to_checkpoint(elapsed=1.0, faults=0), checkpoint)
    # the restored generators continue the same streams
    for name, rng in state.rngs.items():
        assert np.array_equal(rng.random(4), back.rngs[name].random(4)), name


def _flip(path, at: float) -> None:
    data = bytearray(path.read_bytes())
    data[int(at * (len(data) - 1))] ^= 0x01
    path.write_bytes(bytes(data))


@pytest.mark.parametrize("at", [0.3, 0.6, 0.95])
def test_a_flipped_byte_in_the_autoencoder_file_is_named(tmp_path, at):
    job = parse_job(TINY_JOB)
    state = SearchState.fresh(job, HardMaze(steps=100).spec, HardMaze(steps=100).initial_params)
    name, digest = save_autoencoder(tmp_path, 0, state.autoencoder.state_dict())
    save_checkpoint(tmp_path, a_checkpoint(autoencoder_file=name, autoencoder_sha256=digest))
    assert checkpoint_problem(tmp_path) is None
    _flip(tmp_path / name, at)
    message = f"{tmp_path / name}: damaged: its SHA-256 is not the one its checkpoint recorded"
    assert checkpoint_problem(tmp_path) == message
    with pytest.raises(CheckpointError) as caught:
        load_autoencoder(tmp_path, name, digest)
    assert str(caught.value) == message


@pytest.mark.parametrize("at", [0.2, 0.5, 0.8])
def test_a_flipped_byte_in_the_state_is_named(tmp_path, at):
    save_checkpoint(tmp_path, a_checkpoint())
    _flip(tmp_path / STATE_FILE, at)
    with pytest.raises(CheckpointError) as caught:
        load_checkpoint(tmp_path)
    assert str(caught.value).startswith(f"{tmp_path / STATE_FILE}: ")
    assert checkpoint_problem(tmp_path) == str(caught.value)


def test_the_state_checksum_catches_what_the_zip_crc_does_not(tmp_path):
    # an entry rewritten whole, with a CRC to match: only the state's own digest notices
    import io
    import zipfile

    save_checkpoint(tmp_path, a_checkpoint())
    path = tmp_path / STATE_FILE
    with zipfile.ZipFile(path) as old:
        members = {n: old.read(n) for n in old.namelist()}
    changed = io.BytesIO()
    np.save(changed, np.full((35, 10), 7.0, np.float32))
    members["latents.npy"] = changed.getvalue()
    with zipfile.ZipFile(path, "w") as new:
        for n, data in members.items():
            new.writestr(n, data)
    with pytest.raises(CheckpointError, match="damaged: its contents do not match"):
        load_checkpoint(tmp_path)


def test_a_checkpoint_without_digests_still_loads(tmp_path):
    # written by taxons before the digests: no sha256 entry, no autoencoder_sha256
    import json

    c = a_checkpoint()
    meta = {f.name: getattr(c, f.name) for f in dataclasses.fields(Checkpoint)}
    for name in ("population", "latents", "autoencoder_sha256"):
        meta.pop(name)
    np.savez(
        tmp_path / STATE_FILE,
        meta=np.array(json.dumps({"version": 1, **meta})),
        population=c.population,
        latents=c.latents,
    )
    assert_same(load_checkpoint(tmp_path), c)
