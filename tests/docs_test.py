"""What the README and the docs tell a user to write into a job file is a job file's.

``docs/results.md`` once gave ``input_normalisation = "pixel"``, which a job file rejects: a
key and value quoted inline (`` `key = value` ``) that names a job option must be one the
options accept, set in the default maze job.
"""

import re
import tomllib
from dataclasses import fields

import pytest
import tomli_w

from taxons.core.config import AutoencoderConfig, CoverageConfig, EnvironmentConfig, SearchConfig
from taxons.core.job import Job, JobError, parse_job
from tests.conftest import ROOT

SECTIONS = {
    "search": SearchConfig,
    "autoencoder": AutoencoderConfig,
    "coverage": CoverageConfig,
    "environment": EnvironmentConfig,
}
TOP = {f.name for f in fields(Job)} - set(SECTIONS)
QUOTED = re.compile(r"`(?:([a-z_]+)\.)?([a-z_]+) = ([^`\n]+)`")
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]


def quoted_settings() -> list[tuple[str, str, list[str | None], object]]:
    """Each inline `` `key = value` `` of the docs whose key is a job option: where it is
    quoted, the text, the sections it may belong to (None: the top level), its value."""
    found = []
    for doc in DOCS:
        for m in QUOTED.finditer(doc.read_text()):
            section, key, text = m.groups()
            try:
                value = tomllib.loads(f"v = {text}")["v"]
            except tomllib.TOMLDecodeError:
                continue  # prose or code, not a TOML value
            where: list[str | None] = [
                name
                for name, cls in SECTIONS.items()
                if section in (None, name) and key in {f.name for f in fields(cls)}
            ]
            if section is None and key in TOP:
                where.append(None)
            if where:
                found.append((doc.name, m.group(0), where, (key, value)))
    return found


SETTINGS = quoted_settings()


def test_the_docs_quote_job_settings():
    assert len(SETTINGS) >= 10  # the pattern still finds them


@pytest.mark.parametrize(("doc", "text", "where", "setting"), SETTINGS, ids=lambda x: str(x))
def test_a_job_setting_quoted_in_the_docs_is_one_a_job_file_accepts(doc, text, where, setting):
    key, value = setting
    base = tomllib.loads((ROOT / "jobs" / "maze.toml").read_text())
    problems = []
    for section in where:
        raw = {k: dict(v) if isinstance(v, dict) else v for k, v in base.items()}
        (raw.setdefault(section, {}) if section else raw)[key] = value
        try:
            parse_job(tomli_w.dumps(raw), f"{doc}: {text}")
            return
        except JobError as exc:
            problems.append(str(exc))
    pytest.fail("; ".join(problems))


def test_every_local_link_in_the_docs_is_there():
    # docs/results/ was split between the results page's reports and the notebook's
    missing = []
    for doc in [*DOCS, ROOT / "docs" / "notebook" / "README.md"]:
        for target in re.findall(r"\]\(([^)\s#]+)(?:#[^)]*)?\)", doc.read_text()):
            if "://" in target or target.startswith("mailto:"):
                continue
            if not (doc.parent / target).exists():
                missing.append(f"{doc.relative_to(ROOT)}: {target}")
    assert not missing, missing


def test_the_store_docs_table_is_the_columns_the_store_is_made_from():
    from taxons.core.records import schema_table
    from taxons.io import store

    text = (ROOT / "docs" / "store.md").read_text()
    assert schema_table() in text
    assert schema_table() in store.__doc__


def test_the_environment_extras_table_is_the_list_the_tools_look_them_up_in():
    from taxons.envs.extras import EXTRAS, extra, extras_table

    assert extras_table() in (ROOT / "docs" / "environments.md").read_text()
    assert {e.name for e in EXTRAS} >= {"position_units", "rollout", "render_goal", "close"}
    with pytest.raises(KeyError, match="not an environment extra"):
        extra(object(), "colour_of_the_sky")
