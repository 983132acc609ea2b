"""``taxons report``: figures, tables and statistics from run stores and campaigns.

Runs are grouped by their job's name (one experiment: ``maze``, ``ant``, ...), and within a
group by method. For each group the report writes, into ``--out``:

- ``GROUP-coverage.png`` / ``.svg``: coverage against the number of archived policies, one
  curve per method (mean over seeds) with a band of one standard deviation;
- ``GROUP-final.png`` / ``.svg``: final coverage per method, box plots over seeds with every
  seed drawn as a dot;
- ``GROUP-heatmap.png``: the coverage grid of one run (``--heatmap STORE``; by default the
  ``taxons`` run, or else the first method's, with the median final coverage);
- ``GROUP-table.md`` / ``.csv``: final coverage per method (mean, std, median, seeds) and the
  uniformity of the archive (1 - Jensen-Shannon distance to the uniform distribution over the
  grid, :func:`taxons.core.coverage.uniformity`), beside the paper's final figures where it gives
  them;
- ``GROUP-seeds.md`` / ``.csv``: each seed's final coverage, one column per method, so a
  reader sees which seeds are out of order between two methods;
- ``GROUP-tests.md`` / ``.csv``: two-sided Mann-Whitney U tests between every pair of methods
  on final coverage, with Holm's step-down correction over the group's pairs (the paper's code
  applied Sidak's correction under Holm-Bonferroni's name);

and ``report.md`` with every table and figure of every group. "Final" means after the number
of generations that every run of the group has reached, so that an unfinished campaign still
compares methods at equal archive sizes; the tables say which.

It also writes ``runs/GROUP-METHOD-seed-S.run.npz``, one *run digest* per run: all that the
report reads from a store (the coverage history, the archive's positions and generations, the
bounds, the grid and the job), about 45 KB for a full maze run, whose store is 170 MB. A
digest is an input like a store, so a report can be made again, or extended with new seeds,
without the stores:
``taxons report docs/results/x/runs store/more-seeds --out ...``. Stores are where runs
live; digests are what a results directory keeps of them.
"""

from __future__ import annotations

import shlex
from collections import defaultdict
from dataclasses import replace
from pathlib import Path

import numpy as np

from taxons.io.digest import DIGEST_SUFFIX, RunResult, is_digest, load_run, save_digest
from taxons.io.figures import (
    coverage_figure,
    display_name,
    final_figure,
    heatmap_figure,
    method_of,
)
from taxons.io.store import ARCHIVE_FILE, is_store, stores_under
from taxons.tools.report.rendering import (
    markdown_tables,
    paper_markdown,
    platforms_markdown,
    seeds_markdown,
    write_csv,
)
from taxons.tools.report.statistics import (
    PAPER_BUDGET,
    PAPER_COMPARISONS,
    PAPER_FINAL_COVERAGE,
    archive_at,
    group_tables,
    paper_comparisons,
    seed_rows,
)

__all__ = ["ReportError", "find_stores", "remake_command", "write_report"]


class ReportError(ValueError):
    """Inputs that cannot make one report (the message names them)."""


def find_stores(paths: list[Path]) -> list[Path]:
    """Every run at or under ``paths``: a store, a run digest, a campaign's directory or file,
    or a directory of digests (a report's ``runs/``).

    Raises:
        FileNotFoundError: a path does not exist or holds no store or digest.
    """
    from taxons.run.campaign import load_campaign

    stores: list[Path] = []
    for path in paths:
        path = Path(path)
        if path.is_file() and path.suffix == ".toml":
            path = load_campaign(path).store
        if not path.exists():
            raise FileNotFoundError(f"{path}: no such store, run digest or campaign")
        if (path.is_file() and is_digest(path)) or is_store(path):
            found = [path]
        else:
            found = stores_under(path) + sorted(path.rglob(f"*{DIGEST_SUFFIX}"))
        if not found:
            raise FileNotFoundError(
                f"{path}: holds no run store (no {ARCHIVE_FILE} under it) and no run digest "
                f"(*{DIGEST_SUFFIX})"
            )
        stores += found
    return list(dict.fromkeys(stores))


def is_own_digest(run: RunResult, out: Path) -> bool:
    """Whether ``run`` was read from the digest that a report into ``out`` writes for it."""
    own = out / "runs" / run.digest_name
    return own.exists() and own.resolve() == Path(run.store).resolve()


def remake_command(
    out: Path, *, compare: str | None = None, against: str | None = None, heatmap: str | None = None
) -> list[str]:
    """The ``taxons report`` arguments that make the report in ``out`` again from its digests
    alone (``out/runs``), into a directory ``DIR`` of one's choosing: the same tables, tests and
    heatmap. ``--at`` is not among them, as the digests a report writes are already cut;
    ``heatmap`` is the chosen run's digest name in ``out/runs``."""
    args = ["taxons", "report", f"{out}/runs", "--out", "DIR"]
    if compare is not None:
        args += ["--compare", compare]
    if against is not None:
        args += ["--against", against]
    if heatmap is not None:
        args += ["--heatmap", f"{out}/runs/{heatmap}"]
    return args


def write_report(
    stores: list[Path],
    out: Path,
    heatmap: Path | None = None,
    compare: str | None = None,
    against: str | None = None,
    at: int | None = None,
) -> Path:
    """Writes the report of ``stores`` into ``out``; returns the path of ``report.md``.

    With ``compare``, every run goes into one group of that name and its row is
    ``job:method``: variants of one experiment (job files that differ in an option) side by
    side, with the same tests as the methods of one job.

    With ``against``, each group's tests are that method (a row name: ``job:method`` with
    ``compare``) against each other method only, and Holm's adjustment runs over those pairs:
    the paper's reported tests are TAXONS against each of the others. Every group must hold it.

    Runs of several budgets in one group (a screen beside full runs) are all counted at the
    shortest run's generation: the tables, the tests and the heatmap. The coverage figure
    draws each run whole.

    With ``at``, every run is first cut to its first ``at`` generations (:meth:`RunResult.cut`):
    a budget of one's choosing (full runs beside a screen at the screen's budget), and the
    digests written to ``runs/`` are the cut runs, so that a report made from them is this one.
    A run with fewer generations is refused, and so is a longer digest that is itself one of
    ``out/runs``' files, which cutting would overwrite; either before anything is written.
    """
    runs = _loaded(stores, out, at)
    seen = {r.digest_name for r in runs}
    # the rows as the tables show them; the digests keep each run's own group and method
    shown = runs
    if compare is not None:
        shown = [replace(r, group=compare, method=f"{r.group}:{r.method}") for r in runs]
    groups: dict[str, list[RunResult]] = defaultdict(list)
    for r in shown:
        groups[r.group].append(r)
    if against is not None:
        # checked before anything is written, so that a wrong name leaves the directory as it was
        for group, members in sorted(groups.items()):
            names = {r.method for r in members}
            if against not in names:
                raise ReportError(
                    f"--against {against}: not a method of {group} (its methods: "
                    f"{', '.join(sorted(names))})"
                )
    picked = None
    if heatmap is not None:
        chosen = Path(heatmap).resolve()
        picked = next((r for r in runs if r.store.resolve() == chosen), None)
        if picked is None:
            raise ReportError(f"--heatmap {heatmap}: not one of the stores in this report")
    _write_digests(runs, out, seen)
    sections = [
        _write_group(out, group, members, picked=picked, compare=compare, against=against)
        for group, members in sorted(groups.items())
    ]
    report = out / "report.md"
    listing = "\n".join(f"- `{s}`" for s in stores)
    chosen_digest = picked.digest_name if picked is not None else None
    remake = shlex.join(
        remake_command(out, compare=compare, against=against, heatmap=chosen_digest)
    )
    report.write_text(
        "# taxons report\n\n"
        + "\n\n".join(s for s in sections if s is not None)
        + f"\n\n{platforms_markdown(shown)}"
        + f"\n\nRuns read (stores and run digests):\n\n{listing}\n\n"
        + f"Each run's digest is in `runs/`: `{remake}` makes this report again without the "
        "stores.\n"
    )
    return report


def _loaded(stores: list[Path], out: Path, at: int | None) -> list[RunResult]:
    """The runs of ``stores``, each once, cut to ``at`` generations where given.

    Raises:
        ReportError: a run given twice, one shorter than ``at``, or one of this report's own
            digests that cutting would overwrite.
    """
    runs = [load_run(s) for s in stores]
    seen: dict[str, Path] = {}
    for r in runs:
        if r.digest_name in seen:
            raise ReportError(
                f"{seen[r.digest_name]} and {r.store}: the same run twice ({r.group} {r.method} "
                f"seed {r.seed}); give each run once, as a store or as its digest"
            )
        seen[r.digest_name] = r.store
    if at is None:
        return runs
    for r in runs:
        if r.generations < at:
            raise ReportError(
                f"--at {at}: {r.store} has {r.generations} generations, fewer than {at}"
            )
        if r.generations > at and is_own_digest(r, out):
            raise ReportError(
                f"--at {at}: {r.store} is this report's own digest, of {r.generations} "
                f"generations, which cutting to {at} would overwrite; write the report to "
                "another --out"
            )
    return [r.cut(at) for r in runs]


def _write_digests(runs: list[RunResult], out: Path, names: set[str]) -> None:
    """Each run's digest into ``out/runs``, which then holds this report's runs only, so that
    a report made from it is this one."""
    out.mkdir(parents=True, exist_ok=True)
    (out / "runs").mkdir(exist_ok=True)
    for r in runs:
        if not is_own_digest(r, out):
            save_digest(r, out / "runs" / r.digest_name)
    for stale in (out / "runs").glob(f"*{DIGEST_SUFFIX}"):
        if stale.name not in names:
            stale.unlink()


def _write_group(
    out: Path,
    group: str,
    members: list[RunResult],
    *,
    picked: RunResult | None,
    compare: str | None,
    against: str | None,
) -> str | None:
    """Writes one group's tables, CSVs and figures; returns its section of ``report.md``
    (None for a group with no generation)."""
    with_truth = [r for r in members if not np.isnan(r.bounds).any()]
    if not with_truth:
        return f"## {group}\n\nNo ground truth: no coverage to report.\n"
    generations = min(r.generations for r in with_truth)
    if generations == 0:
        return None
    environment = with_truth[0].environment
    methods, by_method, finals, table, pairs = group_tables(group, with_truth, generations, against)
    archive = int(with_truth[0].archive_size[generations - 1])
    note = f"after {generations} generations (archive of {archive} policies)"
    write_csv(out / f"{group}-table.csv", table, list(table[0]))
    write_csv(out / f"{group}-tests.csv", pairs, ["a", "b", "U", "p", "p_holm"])
    budget = PAPER_BUDGET.get(environment)
    cells = min(r.grid for r in with_truth) ** 2
    ceiling = 100.0 * archive / cells if archive < cells else None
    longest = max(r.generations for r in with_truth)
    table_md, tests_md = markdown_tables(
        group, table, pairs, note, generations, budget, ceiling, against, longest
    )
    (out / f"{group}-table.md").write_text(table_md)
    (out / f"{group}-tests.md").write_text(tests_md)
    paper_md = ""
    if compare is None and environment in PAPER_COMPARISONS:
        paper_rows = paper_comparisons(environment, finals)
        write_csv(out / f"{group}-paper.csv", paper_rows, list(paper_rows[0]))
        paper_md = paper_markdown(group, paper_rows, note)
        (out / f"{group}-paper.md").write_text(paper_md)
    rows = seed_rows(methods, by_method, finals)
    write_csv(out / f"{group}-seeds.csv", rows, ["seed", *methods])
    seeds_md = seeds_markdown(group, methods, rows, note)
    (out / f"{group}-seeds.md").write_text(seeds_md)
    coverage_figure(out, group, methods, by_method, paper_budget=budget, counted=generations)
    final_figure(
        out,
        group,
        methods,
        finals,
        generations=generations,
        paper=PAPER_FINAL_COVERAGE.get(environment, {}),
        paper_budget=budget,
    )
    _heatmap(
        out, group, _heatmap_run(with_truth, picked, by_method, methods, generations), generations
    )
    return (
        f"## {group}\n\n![coverage]({group}-coverage.png)\n\n![final]({group}-final.png)\n\n"
        f"![heatmap]({group}-heatmap.png)\n\n{table_md}\n\n{tests_md}\n\n"
        + (f"{paper_md}\n\n" if paper_md else "")
        + seeds_md
    )


def _heatmap_run(with_truth, picked, by_method, methods, generations: int) -> RunResult:
    """The run whose heatmap a group shows: the one asked for, else TAXONS's (or the first
    method's) run of median final coverage."""
    target = next((r for r in with_truth if picked and r.store == picked.store), None)
    if target is not None:
        return target
    # a row of a comparison is job:method, so TAXONS's rows are found by their method
    pick = [r for r in with_truth if method_of(r.method) == "taxons"]
    pick = sorted(pick or by_method[methods[0]], key=lambda r: r.coverage[generations - 1])
    return pick[(len(pick) - 1) // 2]


def _heatmap(out: Path, group: str, r: RunResult, generations: int) -> None:
    # at the table's generation: a run that went on longer is drawn as the table counts it
    heatmap_figure(
        positions=archive_at(r, generations),
        bounds=r.bounds,
        grid=r.grid,
        environment=r.environment,
        title=(
            f"{group}: {display_name(r.method)} seed {r.seed} after {generations} "
            f"generations, coverage {float(r.coverage[generations - 1]):.1f}%"
        ),
        path=out / f"{group}-heatmap.png",
    )
