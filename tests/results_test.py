"""The results page and its reports, checked against the run digests committed beside them.

A report under ``docs/results/`` that keeps its runs' digests names, on its last line, the
command that makes it again from them alone. Running that command must give the committed
tables, tests and per-seed files to the byte, so a figure on the page is one the digests give
with today's code. And every coverage or test table on ``docs/results.md`` must be one a report
wrote, and the summary at its top each report's figures, so that a headline is neither typed
in by hand nor left behind when a report is made again.
"""

import re
import shlex
from pathlib import Path

import pytest

from tests.conftest import ROOT

RESULTS = ROOT / "docs" / "results"
PAGE = ROOT / "docs" / "results.md"
REMAKE = re.compile(r"`(taxons report [^`]*)` makes this report again without the stores\.")


NOTEBOOK_RESULTS = ROOT / "docs" / "notebook" / "results"


def _remade_reports() -> list[Path]:
    """Every committed report that keeps its digests: the results page's and the notebook's."""
    return sorted(
        d
        for root in (RESULTS, NOTEBOOK_RESULTS)
        for d in root.iterdir()
        if (d / "report.md").is_file() and any((d / "runs").glob("*.run.npz"))
    )


def _tables(text: str) -> list[str]:
    """Each run of consecutive table lines, joined."""
    blocks, current = [], []
    for line in text.splitlines():
        if line.startswith("|"):
            current.append(line)
        elif current:
            blocks.append("\n".join(current))
            current = []
    if current:
        blocks.append("\n".join(current))
    return blocks


def test_every_report_with_digests_names_the_command_that_remakes_it():
    reports = _remade_reports()
    assert reports, "no report under docs/results keeps its digests"
    for d in reports:
        last = (d / "report.md").read_text().rstrip("\n").rsplit("\n", 1)[-1]
        match = REMAKE.search(last)
        assert match, f"{d}: its report's last line names no remake command"
        args = shlex.split(match.group(1))
        assert args[2] == f"{d.relative_to(ROOT)}/runs", d
        assert args[args.index("--out") + 1] == "DIR", d


@pytest.mark.slow
@pytest.mark.parametrize("report", _remade_reports(), ids=lambda d: d.name)
def test_a_committed_report_is_what_its_digests_give(report, tmp_path, monkeypatch):
    from click.testing import CliRunner

    from taxons.cli import main

    monkeypatch.chdir(ROOT)  # the command's paths are the repository's
    args = shlex.split(REMAKE.search((report / "report.md").read_text()).group(1))
    out = tmp_path / "again"
    result = CliRunner().invoke(main, [str(out) if a == "DIR" else a for a in args[1:]])
    assert result.exit_code == 0, result.output
    written = sorted(p.name for p in report.iterdir() if p.is_file())
    made = sorted(p.name for p in out.iterdir() if p.is_file())
    assert set(made) <= set(written), f"{report}: the remake writes files the commit lacks"
    # the figures too, to the byte: a committed figure is one today's code draws
    # (scripts/remake-reports makes them all again)
    figures = [n for n in made if n.endswith((".png", ".svg"))]
    differ = [n for n in figures if (report / n).read_bytes() != (out / n).read_bytes()]
    assert not differ, f"{report}: figures that today's code draws otherwise: {differ}"
    for name in made:
        if name in figures:
            continue
        committed, again = (report / name).read_text(), (out / name).read_text()
        if name == "report.md":  # from "Runs read" on: the stores read, and its own directory
            committed, again = committed.split("\nRuns read")[0], again.split("\nRuns read")[0]
        assert again == committed, f"{report / name} is not what its digests give"


def test_the_results_page_tables_are_the_reports_own():
    reports = "\n".join(p.read_text() for p in RESULTS.glob("*/*.md"))
    headers = ("| method | seeds | mean |", "| methods | U | p | p (Holm) |")
    shown = [t for t in _tables(PAGE.read_text()) if t.startswith(headers)]
    assert len(shown) >= 4, "the results page lost its coverage tables"
    stale = [t.splitlines()[2] for t in shown if t not in reports]
    assert not stale, f"tables on docs/results.md that no report wrote (first rows): {stale}"


def test_the_results_page_figures_exist():
    linked = re.findall(r"\]\((results/[^)\s]+)\)", PAGE.read_text())
    assert linked
    missing = [p for p in linked if not (PAGE.parent / p).is_file()]
    assert not missing, f"figures linked from docs/results.md that are not there: {missing}"


def test_the_results_page_summary_is_its_reports():
    import csv

    text = PAGE.read_text()
    summary = next(t for t in _tables(text) if t.startswith("| environment, generations |"))
    rows = [[c.strip() for c in line.strip("|").split("|")] for line in summary.splitlines()[2:]]
    assert len(rows) == 3
    for env, seeds, taxons, nt, ns, paper, test, report in rows:
        name = report.strip("`")
        (table_csv,) = (RESULTS / name).glob("*-table.csv")
        group = table_csv.name[: -len("-table.csv")]
        table = {r["method"]: r for r in csv.DictReader(table_csv.open())}
        for method, shown in (("taxons", taxons), ("nt", nt), ("ns", ns)):
            assert shown == f"{float(table[method]['mean']):.2f}", (env, method)
            assert seeds == table[method]["seeds"], (env, method)
        assert paper == f"{float(table['taxons']['paper']):.2f}, {float(table['ns']['paper']):.2f}"
        tests = {
            (r["a"], r["b"]): r
            for r in csv.DictReader((RESULTS / name / f"{group}-tests.csv").open())
        }
        pair = tests[("taxons", "nt")]
        assert test == f"{float(pair['p']):.3g} ({float(pair['p_holm']):.3g})", env


def test_the_first_screen_setups_are_their_reports():
    """The first screen's table of the paper's set-up beside the default: every figure is a
    report's (the report and the row each cell reads are named here)."""
    import csv

    text = PAGE.read_text()
    table = next(t for t in _tables(text) if t.startswith("| set-up, per environment and budget |"))
    rows = [[c.strip() for c in line.strip("|").split("|")] for line in table.splitlines()[2:]]
    # environment -> (paper set-up report, its row), default report
    cells = {
        "hard maze, 1000": (("maze-paper-1000", "taxons"), "maze-default-1000"),
        "ant, 500": (("ant-500-setups", "ant-paper:taxons"), "ant-500"),
        "kuka, 1000": (None, "kuka-full-episode-1000"),
    }

    def read(name):
        (path,) = (RESULTS / name).glob("*-table.csv")
        return {r["method"]: r for r in csv.DictReader(path.open())}

    def shown(row):
        return f"{float(row['mean']):.2f} ({row['seeds']})"

    assert [r[0] for r in rows] == list(cells)
    for env, paper_setup, default, nt, paper, _ in rows:
        setup, default_report = cells[env]
        if setup is None:
            assert paper_setup == "not run"
        else:
            assert paper_setup == shown(read(setup[0])[setup[1]]), env
        ours = read(default_report)
        assert default == shown(ours["taxons"]) and nt == shown(ours["nt"]), env
        assert paper == f"{float(ours['taxons']['paper']):.2f}", env


def test_the_results_page_commands_are_its_reports_own():
    # the page once made maze-default-1000 without --heatmap (the median seed's) while its
    # committed heatmap was seed 0's, the best: a command block that makes a committed report
    # must be the one its report.md names
    blocks = re.findall(r"```bash\n(.*?)```", PAGE.read_text(), flags=re.S)
    code = "\n".join(blocks).replace("\\\n", " ")
    checked = 0
    for found in re.finditer(r"taxons report (docs/results/[\w.-]+)/runs[^\n#]*", code):
        words = shlex.split(found.group(0))
        if "--out" not in words or words.index("--out") + 1 >= len(words):
            continue
        out = words[words.index("--out") + 1]
        report = ROOT / out / "report.md"
        remake = REMAKE.search(report.read_text()) if report.is_file() else None
        assert remake is not None, f"{out}: no report that names its command"
        want = shlex.split(remake.group(1))
        want[want.index("--out") + 1] = out
        assert sorted(words) == sorted(want), (words, want)
        checked += 1
    assert checked >= 5


def test_the_front_page_table_is_the_results_page_s():
    readme = _tables((ROOT / "README.md").read_text())
    assert len(readme) == 1, "the README has one table: the results against the paper"
    assert readme[0] in _tables(PAGE.read_text())
