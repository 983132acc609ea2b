"""Run digests are input: every field is checked, and a damaged or crafted one is refused in
one line naming the file and the field, by report, reproduce and campaign --kept alike."""

import json

import numpy as np
import pytest
from click.testing import CliRunner

from taxons.cli import main
from taxons.io.digest import DigestError, load_digest, save_digest
from tests.tools.report_test import _run


@pytest.fixture
def digest(tmp_path):
    run = _run(tmp_path)
    path = tmp_path / run.digest_name
    save_digest(run, path)
    return path


def _rewrite(path, **changes):
    with np.load(path) as d:
        fields = dict(d)
    fields.update(changes)
    for name, value in changes.items():
        if value is None:
            del fields[name]
    with open(path, "wb") as f:
        np.savez(f, **fields)


CRAFTED = [
    ({"seed": np.str_("zero")}, "seed", "expected an integer"),
    ({"seed": np.int64(-1)}, "seed", "out of range"),
    ({"version": np.str_("1")}, None, "version ?"),
    ({"provenance": np.str_('{"a": 1}')}, "provenance", "a list of session records"),
    ({"provenance": np.str_("[")}, "provenance", "not JSON"),
    ({"bounds": np.zeros(3)}, "bounds", "2-D numeric"),
    ({"bounds": np.array([[600.0, 0.0], [0.0, 600.0]])}, "bounds", "below its upper"),
    ({"grid": np.int64(10**9)}, "grid", "out of range"),
    ({"grid": np.array([50, 50])}, "grid", "expected an integer"),
    ({"positions": np.zeros((30, 3))}, "positions", "shape"),
    ({"positions": np.full((30, 2), np.nan)}, "positions", "not finite"),
    ({"coverage": np.full(6, 150.0)}, "coverage", "0-100"),
    ({"coverage": np.zeros(5)}, "archive_size", "generations"),
    ({"archive_size": np.array([5, 10, 5, 20, 25, 30])}, "archive_size", "non-decreasing"),
    ({"archive_generation": np.repeat(np.arange(6), 5)[::-1].copy()}, "archive_generation", ""),
    ({"archive_generation": np.repeat(np.arange(6), 5) + 3}, "archive_generation", ""),
    ({"method": np.str_("hill-climb")}, "method", "not one of"),
    ({"method": np.str_("nt")}, "method", "its job text says"),
    ({"seed": np.int64(3)}, "seed", "its job text says"),
    ({"environment": np.str_("ant")}, "environment", "its job text says"),
    ({"job": np.str_("name = ")}, "job", "not valid TOML"),
    ({"group": np.array(["a", "b"])}, "group", "expected a string"),
    ({"coverage": None}, None, "without its 'coverage' field"),
]


@pytest.mark.parametrize("changes, field, message", CRAFTED)
def test_a_crafted_field_is_refused_naming_it(digest, changes, field, message):
    _rewrite(digest, **changes)
    with pytest.raises(DigestError) as caught:
        load_digest(digest)
    text = str(caught.value)
    assert text.startswith(str(digest)) and "\n" not in text
    if field is not None:
        assert f"field {field!r}" in text, text
    assert message in text, text


def test_every_flipped_byte_is_refused_or_read_whole(digest):
    data = digest.read_bytes()
    refused = 0
    for offset in range(0, len(data), max(1, len(data) // 300)):
        damaged = bytearray(data)
        damaged[offset] ^= 0xFF
        digest.write_bytes(bytes(damaged))
        try:
            load_digest(digest)
        except DigestError:
            refused += 1
    assert refused > 0


@pytest.mark.parametrize("command", ["report", "reproduce"])
def test_the_commands_say_one_line_for_a_damaged_digest(digest, tmp_path, command):
    data = bytearray(digest.read_bytes())
    data[203] ^= 0x01  # inside the first compressed member (zlib.error before)
    digest.write_bytes(bytes(data))
    args = [command, str(digest)] + (["--out", str(tmp_path / "r")] if command == "report" else [])
    result = CliRunner().invoke(main, args)
    assert result.exit_code == 2, result.output
    assert result.exception is None or isinstance(result.exception, SystemExit)
    lines = [line for line in result.output.splitlines() if line.strip()]
    assert len(lines) == 1 and str(digest) in lines[0], result.output


def test_reproduce_bounds_a_recorded_thread_count(digest, tmp_path):
    from taxons.tools.reproduce import recorded_threads

    for threads in (100000, -1, "x"):
        _rewrite(digest, provenance=np.str_(json.dumps([{"torch_threads": threads}])))
        with pytest.raises(DigestError, match="torch_threads"):
            recorded_threads(load_digest(digest))
