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
  grid, :func:`taxons.coverage.uniformity`), beside the paper's final figures where it gives
  them;
- ``GROUP-tests.md`` / ``.csv``: two-sided Mann-Whitney U tests between every pair of methods
  on final coverage, with Holm's step-down correction over the group's pairs (the paper's code
  applied Sidak's correction under Holm-Bonferroni's name);

and ``report.md`` with every table and figure of every group. "Final" means after the number
of generations that every run of the group has reached, so that an unfinished campaign still
compares methods at equal archive sizes; the tables say which.
"""

from __future__ import annotations

import csv
import io
import math
from collections import defaultdict
from dataclasses import dataclass, replace
from itertools import combinations
from pathlib import Path

import numpy as np

from taxons.coverage import uniformity
from taxons.figures import coverage_figure, final_figure, heatmap_figure
from taxons.methods import METHODS
from taxons.store import Store

__all__ = ["PAPER_FINAL_COVERAGE", "RunResult", "find_stores", "holm", "load_run", "write_report"]

#: Final coverage (%) the paper's text gives (Section V); the others are only in its figures.
PAPER_FINAL_COVERAGE = {
    "maze": {"taxons": 66.02, "ns": 72.99},
    "ant": {"taxons": 41.55, "ns": 55.88},
    "kuka": {"taxons": 39.2, "ns": 63.9},
}

#: The budgets (generations of 100 policies) those figures are at (the paper's code; the
#: kuka's from the paper's text, docs/reference-facts).
PAPER_BUDGET = {"maze": 1000, "ant": 500, "kuka": 1000}


@dataclass
class RunResult:
    """What the report reads from one store."""

    store: Path
    group: str
    environment: str
    method: str
    seed: int
    archive_size: np.ndarray
    coverage: np.ndarray
    positions: np.ndarray
    archive_generation: np.ndarray
    bounds: np.ndarray
    grid: int

    @property
    def generations(self) -> int:
        return len(self.coverage)


def find_stores(paths: list[Path]) -> list[Path]:
    """Every run store at or under ``paths`` (a store, a campaign's directory or file).

    Raises:
        FileNotFoundError: a path does not exist or holds no store.
    """
    from taxons.campaign import load_campaign

    stores: list[Path] = []
    for path in paths:
        path = Path(path)
        if path.is_file() and path.suffix == ".toml":
            path = load_campaign(path).store
        if not path.exists():
            raise FileNotFoundError(f"{path}: no such store or campaign")
        found = (
            [path]
            if (path / "archive.h5").exists()
            else sorted(p.parent for p in path.rglob("archive.h5"))
        )
        if not found:
            raise FileNotFoundError(f"{path}: holds no run store (no archive.h5 under it)")
        stores += found
    return list(dict.fromkeys(stores))


def load_run(path: Path) -> RunResult:
    with Store.open(path) as store:
        job, identity = store.job, store.identity
        history = store.history()
        archive = store.archive()
        return RunResult(
            store=path,
            group=job.name,
            environment=str(identity["environment"]),
            method=str(identity["method"]),
            seed=int(identity["seed"]),
            archive_size=history["archive_size"],
            coverage=history["coverage"],
            positions=archive["positions"],
            archive_generation=archive["generation"],
            bounds=store.bounds,
            grid=job.coverage.grid,
        )


def holm(pvalues: list[float]) -> list[float]:
    """Holm's step-down adjusted p-values, in the order given (NaN stays NaN).

    Sorted ascending, the i-th of m p-values (i from 0) becomes ``(m - i) p``, made
    non-decreasing along the order and capped at 1.
    """
    p = np.asarray(pvalues, dtype=np.float64)
    valid = np.flatnonzero(~np.isnan(p))
    out = np.full(len(p), np.nan)
    m = len(valid)
    running = 0.0
    for rank, i in enumerate(valid[np.argsort(p[valid], kind="stable")]):
        running = max(running, min(1.0, (m - rank) * p[i]))
        out[i] = running
    return out.tolist()


def _method_order(methods) -> list[str]:
    return [m for m in METHODS if m in methods] + sorted(set(methods) - set(METHODS))


def _final(run: RunResult, generations: int) -> tuple[float, float]:
    """Coverage and uniformity of ``run``'s archive after ``generations``."""
    cov = float(run.coverage[generations - 1])
    positions = run.positions[run.archive_generation < generations]
    return cov, uniformity(positions, run.bounds, run.grid)


def _tables(group: str, runs: list[RunResult], generations: int):
    by_method: dict[str, list[RunResult]] = defaultdict(list)
    for r in runs:
        by_method[r.method].append(r)
    methods = _method_order(by_method)
    finals = {m: [_final(r, generations) for r in by_method[m]] for m in methods}
    paper = PAPER_FINAL_COVERAGE.get(runs[0].environment, {})
    table = []
    for m in methods:
        cov = np.array([c for c, _ in finals[m]])
        uni = np.array([u for _, u in finals[m]])
        table.append(
            {
                "method": m,
                "seeds": len(cov),
                "mean": cov.mean(),
                "std": cov.std(ddof=1) if len(cov) > 1 else float("nan"),
                "median": float(np.median(cov)),
                "uniformity_mean": float(np.mean(uni)),
                "paper": paper.get(m.rpartition(":")[2], float("nan")),
            }
        )
    from scipy.stats import mannwhitneyu

    pairs = []
    for a, b in combinations(methods, 2):
        x = [c for c, _ in finals[a]]
        y = [c for c, _ in finals[b]]
        if len(x) >= 2 and len(y) >= 2:
            result = mannwhitneyu(x, y, alternative="two-sided")
            pairs.append({"a": a, "b": b, "U": float(result.statistic), "p": float(result.pvalue)})
        else:
            pairs.append({"a": a, "b": b, "U": float("nan"), "p": float("nan")})
    for pair, adjusted in zip(pairs, holm([p["p"] for p in pairs]), strict=True):
        pair["p_holm"] = adjusted
    return methods, by_method, finals, table, pairs


def _fmt(value: float, digits: int = 2) -> str:
    return "" if isinstance(value, float) and math.isnan(value) else f"{value:.{digits}f}"


def _pfmt(value: float) -> str:
    return "n/a" if math.isnan(value) else f"{value:.3g}"


def _write_csv(path: Path, rows: list[dict], fields: list[str]) -> None:
    # 6 significant digits: the coverage's float sums otherwise print as 0.8200000000000001
    def tidy(value):
        return float(f"{value:.6g}") if isinstance(value, float) else value

    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=fields)
        writer.writeheader()
        writer.writerows({k: tidy(v) for k, v in row.items()} for row in rows)


def _smallest_p(n: int) -> float:
    """The smallest two-sided exact Mann-Whitney p with n runs on each side (complete
    separation): 2 / C(2n, n)."""
    return min(1.0, 2.0 / math.comb(2 * n, n))


def _markdown_tables(
    group: str,
    table: list[dict],
    pairs: list[dict],
    note: str,
    generations: int = 0,
    budget: int | None = None,
) -> tuple[str, str]:
    out = io.StringIO()
    out.write(f"Final coverage (%) of `{group}` {note}\n\n")
    out.write("| method | seeds | mean | std | median | uniformity | paper, full budget |\n")
    out.write("| --- | ---: | ---: | ---: | ---: | ---: | ---: |\n")
    for row in table:
        out.write(
            f"| {row['method']} | {row['seeds']} | {_fmt(row['mean'])} | {_fmt(row['std'])} | "
            f"{_fmt(row['median'])} | {_fmt(row['uniformity_mean'], 3)} | {_fmt(row['paper'])} |\n"
        )
    ranked = sorted(table, key=lambda row: -row["mean"])
    out.write("\nOrder by mean final coverage: " + " > ".join(r["method"] for r in ranked) + "\n")
    if budget is not None and generations < budget:
        out.write(
            f"\nThese runs stop at {generations} generations; the paper's column is its figure "
            f"at its full budget ({budget} generations), not a comparison at this budget.\n"
        )
    coverage_table = out.getvalue()
    out = io.StringIO()
    out.write(
        f"Pairwise two-sided Mann-Whitney U tests on the final coverage of `{group}` {note}, "
        "p-values adjusted with Holm's method over all pairs (n/a: fewer than 2 seeds)\n\n"
    )
    seeds = sorted({row["seeds"] for row in table})
    if seeds and seeds[0] < 5:
        n = seeds[0]
        smallest = _smallest_p(n)
        limit = (
            ": these tests cannot show a difference at 0.05, whatever the data"
            if smallest >= 0.05
            else ", before Holm's adjustment over the pairs"
        )
        out.write(
            f"With {n} seed{'s' if n != 1 else ''} a side the smallest two-sided p the test "
            f"can give is {smallest:.3g}{limit}.\n\n"
        )
    out.write("| methods | U | p | p (Holm) |\n| --- | ---: | ---: | ---: |\n")
    for p in pairs:
        out.write(
            f"| {p['a']} vs {p['b']} | {_fmt(p['U'], 1)} | {_pfmt(p['p'])} | "
            f"{_pfmt(p['p_holm'])} |\n"
        )
    return coverage_table, out.getvalue()


def write_report(
    stores: list[Path], out: Path, heatmap: Path | None = None, compare: str | None = None
) -> Path:
    """Writes the report of ``stores`` into ``out``; returns the path of ``report.md``.

    With ``compare``, every run goes into one group of that name and its row is
    ``job:method``: variants of one experiment (job files that differ in an option) side by
    side, with the same tests as the methods of one job.
    """
    out.mkdir(parents=True, exist_ok=True)
    runs = [load_run(s) for s in stores]
    if compare is not None:
        runs = [replace(r, group=compare, method=f"{r.group}:{r.method}") for r in runs]
    groups: dict[str, list[RunResult]] = defaultdict(list)
    for r in runs:
        groups[r.group].append(r)
    chosen = Path(heatmap).resolve() if heatmap is not None else None
    if chosen is not None and chosen not in {r.store.resolve() for r in runs}:
        raise ValueError(f"--heatmap {heatmap}: not one of the stores in this report")
    sections = []
    for group, members in sorted(groups.items()):
        with_truth = [r for r in members if not np.isnan(r.bounds).any()]
        if not with_truth:
            sections.append(f"## {group}\n\nNo ground truth: no coverage to report.\n")
            continue
        generations = min(r.generations for r in with_truth)
        if generations == 0:
            continue
        methods, by_method, finals, table, pairs = _tables(group, with_truth, generations)
        archive = int(with_truth[0].archive_size[generations - 1])
        note = f"after {generations} generations (archive of {archive} policies)"
        _write_csv(out / f"{group}-table.csv", table, list(table[0]))
        _write_csv(out / f"{group}-tests.csv", pairs, ["a", "b", "U", "p", "p_holm"])
        budget = PAPER_BUDGET.get(with_truth[0].environment)
        table_md, tests_md = _markdown_tables(group, table, pairs, note, generations, budget)
        (out / f"{group}-table.md").write_text(table_md)
        (out / f"{group}-tests.md").write_text(tests_md)
        target = next((r for r in with_truth if chosen and r.store.resolve() == chosen), None)
        if target is None:
            pick = by_method["taxons"] if "taxons" in by_method else by_method[methods[0]]
            pick = sorted(pick, key=lambda r: r.coverage[generations - 1])
            target = pick[(len(pick) - 1) // 2]
        coverage_figure(out, group, methods, by_method)
        final_figure(out, group, methods, finals)
        r = target
        heatmap_figure(
            positions=r.positions,
            bounds=r.bounds,
            grid=r.grid,
            environment=r.environment,
            title=f"{group}: {r.method} seed {r.seed}, coverage {float(r.coverage[-1]):.1f}%",
            path=out / f"{group}-heatmap.png",
        )
        sections.append(
            f"## {group}\n\n![coverage]({group}-coverage.png)\n\n![final]({group}-final.png)\n\n"
            f"![heatmap]({group}-heatmap.png)\n\n{table_md}\n{tests_md}"
        )
    report = out / "report.md"
    listing = "\n".join(f"- `{s}`" for s in stores)
    report.write_text(
        "# taxons report\n\n" + "\n\n".join(sections) + f"\n\nStores read:\n\n{listing}\n"
    )
    return report
