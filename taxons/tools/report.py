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

import csv
import io
import json
import math
import shlex
from collections import defaultdict
from dataclasses import replace
from itertools import combinations
from pathlib import Path

import numpy as np

from taxons.core.coverage import uniformity
from taxons.core.methods import METHODS
from taxons.io.digest import (
    DIGEST_SUFFIX,
    RunResult,
    is_digest,
    load_run,
    save_digest,
)
from taxons.io.figures import (
    coverage_figure,
    display_name,
    final_figure,
    heatmap_figure,
    method_of,
)
from taxons.io.store import ARCHIVE_FILE, is_store, stores_under
from taxons.util.provenance import describe as describe_provenance

__all__ = [
    "PAPER_COMPARISONS",
    "PAPER_FINAL_COVERAGE",
    "ReportError",
    "find_stores",
    "holm",
    "remake_command",
    "write_report",
]

#: Final coverage (%) the paper's text gives (Section V); the others are only in its figures.
PAPER_FINAL_COVERAGE = {
    "maze": {"taxons": 66.02, "ns": 72.99},
    "ant": {"taxons": 41.55, "ns": 55.88},
    "kuka": {"taxons": 39.2, "ns": 63.9},
}

#: Every comparison the paper's Section V states, per environment: (a, direction, b, p), where
#: the direction says how a's final coverage stands to b's (">" above, "<" below, "~" no
#: significant difference, p then None). The paper gives one p for TAXONS against all of its
#: baselines (PNS, RNS, RS and NT: "significantly higher ... in the three experiments").
PAPER_COMPARISONS = {
    env: [("taxons", ">", b, base) for b in ("nt", "pns", "rns", "rs")]
    + [("ns", ">", "taxons", ns)]
    + [("taxo-s", s_dir, "taxons", s_p), ("taxo-n", n_dir, "taxons", n_p)]
    for env, base, ns, s_dir, s_p, n_dir, n_p in (
        ("maze", 3.38e-8, 3.69e-5, "<", 1.53e-6, "~", None),
        ("ant", 1.6e-7, 7.65e-8, ">", 7.69e-8, "<", 7.67e-8),
        ("kuka", 3.94e-8, 3.39e-8, "<", 1.34e-6, "~", None),
    )
}

#: The budgets (generations of 100 policies) those figures are at (the paper's code; the
#: kuka's from the paper's text, docs/reference-facts).
PAPER_BUDGET = {"maze": 1000, "ant": 500, "kuka": 1000}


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


def _archive_at(run: RunResult, generations: int) -> np.ndarray:
    """The final positions of ``run``'s archive after ``generations``."""
    return run.positions[run.archive_generation < generations]


def _final(run: RunResult, generations: int) -> tuple[float, float]:
    """Coverage and uniformity of ``run``'s archive after ``generations``."""
    cov = float(run.coverage[generations - 1])
    return cov, uniformity(_archive_at(run, generations), run.bounds, run.grid)


def _tested(methods, against: str | None):
    """The pairs a report tests: every pair, or with ``against`` those with that method only."""
    return [(a, b) for a, b in combinations(methods, 2) if against is None or against in (a, b)]


def _tables(group: str, runs: list[RunResult], generations: int, against: str | None = None):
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
    for a, b in _tested(methods, against):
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
    # One rule for every float: printf's %.6g, 6 significant digits with trailing zeros dropped,
    # so float sums do not print as 0.8200000000000001 and an integral float (a Mann-Whitney U
    # of 3.0) prints as 3, whatever the data. Any CSV reader parses either form.
    def tidy(value):
        return f"{value:.6g}" if isinstance(value, float) else value

    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=fields)
        writer.writeheader()
        writer.writerows({k: tidy(v) for k, v in row.items()} for row in rows)


def _seed_rows(methods: list[str], by_method, finals) -> list[dict]:
    """One row per seed: each method's final coverage on it (blank where it has no run)."""
    rows: dict[int, dict] = {}
    for m in methods:
        for run, (cov, _) in zip(by_method[m], finals[m], strict=True):
            rows.setdefault(run.seed, {"seed": run.seed})[m] = cov
    return [rows[seed] for seed in sorted(rows)]


def _seeds_markdown(group: str, methods: list[str], rows: list[dict], note: str) -> str:
    out = io.StringIO()
    out.write(f"Final coverage (%) of `{group}` per seed, {note}\n\n")
    out.write("| seed | " + " | ".join(methods) + " |\n")
    out.write("| ---: | " + " | ".join("---:" for _ in methods) + " |\n")
    for row in rows:
        cells = [_fmt(row[m]) if m in row else "" for m in methods]
        out.write(f"| {row['seed']} | " + " | ".join(cells) + " |\n")
    return out.getvalue()


def _smallest_p(n: int, m: int | None = None) -> float:
    """The smallest two-sided exact Mann-Whitney p with n runs on one side and m (n unless
    given) on the other (complete separation): 2 / C(n + m, n)."""
    m = n if m is None else m
    return min(1.0, 2.0 / math.comb(n + m, n))


def _listed(items: list[str]) -> str:
    return items[0] if len(items) == 1 else ", ".join(items[:-1]) + " and " + items[-1]


def _markdown_tables(
    group: str,
    table: list[dict],
    pairs: list[dict],
    note: str,
    generations: int = 0,
    budget: int | None = None,
    ceiling: float | None = None,
    against: str | None = None,
    longest: int = 0,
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
    if longest > generations:
        # runs of several budgets side by side (a screen beside full runs) are compared where
        # all of them are
        out.write(
            f"\nSome of these runs went on to {longest} generations; this table, the tests and "
            f"the heatmap count every run at {generations}, the shortest run's.\n"
        )
    if budget is not None and generations < budget:
        these = "These runs stop" if longest <= generations else "These figures are"
        out.write(
            f"\n{these} at {generations} generations; the paper's column is its figure "
            f"at its full budget ({budget} generations), not a comparison at this budget.\n"
        )
    if ceiling is not None:
        # a short run's archive holds fewer policies than the grid has cells, so its coverage
        # is bounded by the archive's size before the search has any say
        out.write(
            f"\nNo run here can exceed {_fmt(ceiling)} %: an archive can fill at most one cell "
            "per policy it holds.\n"
        )
    coverage_table = out.getvalue()
    out = io.StringIO()
    family = "all pairs" if against is None else f"the pairs with {against}"
    out.write(
        f"Pairwise two-sided Mann-Whitney U tests on the final coverage of `{group}` {note}, "
        f"p-values adjusted with Holm's method over {family} (n/a: fewer than 2 seeds)\n\n"
    )
    # a method with one seed is tested against nothing (n/a), and the bound falls with the
    # seeds on both sides, so the weakest bound is that of the thinnest pair that is tested
    seeds = {row["method"]: row["seeds"] for row in table}
    tested = [(a, b) for a, b in _tested(seeds, against) if min(seeds[a], seeds[b]) >= 2]
    bound = {pair: _smallest_p(seeds[pair[0]], seeds[pair[1]]) for pair in tested}
    if tested:
        n, m = sorted(seeds[side] for side in max(tested, key=bound.get))
        smallest = max(bound.values())
        if n < 5:
            weak = [f"{a} vs {b}" for a, b in tested if bound[(a, b)] >= 0.05]
            if not weak:
                limit = ", before Holm's adjustment over the pairs"
            else:
                who = "these tests" if len(weak) == len(tested) else _listed(weak)
                limit = f": {who} cannot show a difference at 0.05, whatever the data"
            sides = f"{n} seeds a side" if n == m else f"{n} seeds against {m}"
            out.write(
                f"With {sides} the smallest two-sided p the test can give is "
                f"{smallest:.3g}{limit}.\n\n"
            )
        # Holm multiplies the smallest p by the number of pairs, so a large family can put
        # every pair out of reach even where each pair alone could reach 0.05
        best = len(tested) * min(bound.values())
        if len(tested) > 1 and best >= 0.05:
            hint = (
                ""
                if against is not None
                else "; `--against METHOD` tests one method against the others only"
            )
            out.write(
                f"Holm's adjustment over {len(tested)} pairs multiplies the smallest p by "
                f"{len(tested)}: after it no pair can fall below {min(best, 1.0):.3g}, whatever "
                f"the data{hint}.\n\n"
            )
    if len(table) < 2:
        return coverage_table, f"No tests in `{group}`: one method, nothing to test it against.\n"
    out.write("| methods | U | p | p (Holm) |\n| --- | ---: | ---: | ---: |\n")
    for p in pairs:
        out.write(
            f"| {p['a']} vs {p['b']} | {_fmt(p['U'], 1)} | {_pfmt(p['p'])} | "
            f"{_pfmt(p['p_holm'])} |\n"
        )
    return coverage_table, out.getvalue()


def _paper_comparisons(environment: str, finals: dict) -> list[dict]:
    """The paper's stated comparisons for ``environment`` (:data:`PAPER_COMPARISONS`) against
    this report's runs: each side's mean, a two-sided Mann-Whitney U test, Holm's adjustment
    over the rows tested here, and whether the paper's finding reproduces (``yes``: the same
    direction, significant after Holm, or for "~" no significant difference; ``direction``:
    the same direction, not significant; ``no``: the other way, or a difference where the
    paper found none; ``n/a``: a method without two seeds here)."""
    from scipy.stats import mannwhitneyu

    rows = []
    for a, direction, b, paper_p in PAPER_COMPARISONS.get(environment, []):
        x = [c for c, _ in finals.get(a, [])]
        y = [c for c, _ in finals.get(b, [])]
        row = {
            "a": a,
            "paper": direction,
            "b": b,
            "paper_p": float("nan") if paper_p is None else paper_p,
            "mean_a": float(np.mean(x)) if x else float("nan"),
            "mean_b": float(np.mean(y)) if y else float("nan"),
            "seeds": f"{len(x)}/{len(y)}",
            "U": float("nan"),
            "p": float("nan"),
        }
        if len(x) >= 2 and len(y) >= 2:
            test = mannwhitneyu(x, y, alternative="two-sided")
            row["U"], row["p"] = float(test.statistic), float(test.pvalue)
        rows.append(row)
    for row, adjusted in zip(rows, holm([r["p"] for r in rows]), strict=True):
        row["p_holm"] = adjusted
        if math.isnan(row["p"]):
            row["reproduced"] = "n/a"
            continue
        a_mean, b_mean = row["mean_a"], row["mean_b"]
        ours = ">" if a_mean > b_mean else "<" if a_mean < b_mean else "~"
        significant = adjusted < 0.05
        if row["paper"] == "~":
            row["reproduced"] = "no" if significant else "yes"
        elif ours == row["paper"]:
            row["reproduced"] = "yes" if significant else "direction"
        else:
            row["reproduced"] = "no"
    return rows


def _paper_markdown(group: str, rows: list[dict], note: str) -> str:
    out = io.StringIO()
    out.write(
        f"### {group}: the paper's comparisons\n\nEvery comparison the paper's Section V "
        f"states, against these runs {note}: the paper's direction and p (one p for TAXONS "
        "against all its baselines), ours (two-sided Mann-Whitney U, Holm's adjustment over "
        "this table's tested rows). *yes*: the paper's finding holds (the same direction and "
        "Holm p < 0.05; for ~, no significant difference); *direction*: the same direction, "
        "not significant; *no*: the other way, or a difference the paper did not find.\n\n"
    )
    out.write(
        "| comparison | paper | paper p | means | seeds | U | p | p (Holm) | reproduced |\n"
        "| --- | :---: | ---: | --- | ---: | ---: | ---: | ---: | --- |\n"
    )
    for r in rows:
        names = f"{display_name(r['a'])} vs {display_name(r['b'])}"
        means = f"{_fmt(r['mean_a'])} vs {_fmt(r['mean_b'])}"
        out.write(
            f"| {names} | {r['paper']} | {_pfmt(r['paper_p'])} | {means} | {r['seeds']} | "
            f"{_fmt(r['U'], 1)} | {_pfmt(r['p'])} | {_pfmt(r['p_holm'])} | {r['reproduced']} |\n"
        )
    return out.getvalue()


def _platforms_markdown(runs: list[RunResult]) -> str:
    """What the runs ran on, one row per distinct platform, with the runs on it: torch's
    kernels differ between CPUs and thread counts, so runs of one seed on two rows may differ."""
    rows: dict[str, list[str]] = defaultdict(list)
    # in the runs' own order, not the order they were read in: a report made from its stores
    # and made again from its digests lists the same rows
    for r in sorted(runs, key=lambda r: (r.group, r.method, r.seed)):
        name = f"{r.group} {r.method} seed {r.seed}"
        sessions = json.loads(r.provenance or "[]")
        lines = dict.fromkeys(describe_provenance(s) for s in sessions) or {"not recorded": None}
        for line in lines:
            rows[line].append(name)
    out = ["## What the runs ran on\n"]
    out.append(
        "Runs of one seed on two platforms can differ: torch's kernels change with the CPU "
        "and the thread count (docs/reproducing.md).\n"
    )
    out.append("| platform | runs |\n| --- | --- |")
    for line, names in rows.items():
        out.append(f"| {line} | {len(names)}: {', '.join(names)} |")
    return "\n".join(out) + "\n"


def _is_own_digest(run: RunResult, out: Path) -> bool:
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
    runs = [load_run(s) for s in stores]
    seen: dict[str, Path] = {}
    for r in runs:
        if r.digest_name in seen:
            raise ReportError(
                f"{seen[r.digest_name]} and {r.store}: the same run twice ({r.group} {r.method} "
                f"seed {r.seed}); give each run once, as a store or as its digest"
            )
        seen[r.digest_name] = r.store
    if at is not None:
        for r in runs:
            if r.generations < at:
                raise ReportError(
                    f"--at {at}: {r.store} has {r.generations} generations, fewer than {at}"
                )
            if r.generations > at and _is_own_digest(r, out):
                raise ReportError(
                    f"--at {at}: {r.store} is this report's own digest, of {r.generations} "
                    f"generations, which cutting to {at} would overwrite; write the report to "
                    "another --out"
                )
        runs = [r.cut(at) for r in runs]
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
    out.mkdir(parents=True, exist_ok=True)
    (out / "runs").mkdir(exist_ok=True)
    for r in runs:
        if not _is_own_digest(r, out):
            save_digest(r, out / "runs" / r.digest_name)
    # runs/ holds this report's runs only, so that a report made from it is this one
    for stale in (out / "runs").glob(f"*{DIGEST_SUFFIX}"):
        if stale.name not in seen:
            stale.unlink()
    picked = None
    if heatmap is not None:
        chosen = Path(heatmap).resolve()
        picked = next((r for r in runs if r.store.resolve() == chosen), None)
        if picked is None:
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
        methods, by_method, finals, table, pairs = _tables(group, with_truth, generations, against)
        archive = int(with_truth[0].archive_size[generations - 1])
        note = f"after {generations} generations (archive of {archive} policies)"
        _write_csv(out / f"{group}-table.csv", table, list(table[0]))
        _write_csv(out / f"{group}-tests.csv", pairs, ["a", "b", "U", "p", "p_holm"])
        budget = PAPER_BUDGET.get(with_truth[0].environment)
        cells = min(r.grid for r in with_truth) ** 2
        ceiling = 100.0 * archive / cells if archive < cells else None
        longest = max(r.generations for r in with_truth)
        table_md, tests_md = _markdown_tables(
            group, table, pairs, note, generations, budget, ceiling, against, longest
        )
        (out / f"{group}-table.md").write_text(table_md)
        (out / f"{group}-tests.md").write_text(tests_md)
        paper_md = ""
        if compare is None and with_truth[0].environment in PAPER_COMPARISONS:
            paper_rows = _paper_comparisons(with_truth[0].environment, finals)
            _write_csv(out / f"{group}-paper.csv", paper_rows, list(paper_rows[0]))
            paper_md = _paper_markdown(group, paper_rows, note)
            (out / f"{group}-paper.md").write_text(paper_md)
        seed_rows = _seed_rows(methods, by_method, finals)
        _write_csv(out / f"{group}-seeds.csv", seed_rows, ["seed", *methods])
        seeds_md = _seeds_markdown(group, methods, seed_rows, note)
        (out / f"{group}-seeds.md").write_text(seeds_md)
        target = next((r for r in with_truth if picked and r.store == picked.store), None)
        if target is None:
            # a row of a comparison is job:method, so TAXONS's rows are found by their method
            pick = [r for r in with_truth if method_of(r.method) == "taxons"]
            pick = sorted(pick or by_method[methods[0]], key=lambda r: r.coverage[generations - 1])
            target = pick[(len(pick) - 1) // 2]
        coverage_figure(out, group, methods, by_method, paper_budget=budget, counted=generations)
        final_figure(
            out,
            group,
            methods,
            finals,
            generations=generations,
            paper=PAPER_FINAL_COVERAGE.get(with_truth[0].environment, {}),
            paper_budget=budget,
        )
        r = target
        # at the table's generation: a run that went on longer is drawn as the table counts it
        heatmap_figure(
            positions=_archive_at(r, generations),
            bounds=r.bounds,
            grid=r.grid,
            environment=r.environment,
            title=(
                f"{group}: {display_name(r.method)} seed {r.seed} after {generations} "
                f"generations, coverage {float(r.coverage[generations - 1]):.1f}%"
            ),
            path=out / f"{group}-heatmap.png",
        )
        sections.append(
            f"## {group}\n\n![coverage]({group}-coverage.png)\n\n![final]({group}-final.png)\n\n"
            f"![heatmap]({group}-heatmap.png)\n\n{table_md}\n\n{tests_md}\n\n"
            + (f"{paper_md}\n\n" if paper_md else "")
            + seeds_md
        )
    report = out / "report.md"
    listing = "\n".join(f"- `{s}`" for s in stores)
    chosen_digest = picked.digest_name if picked is not None else None
    remake = shlex.join(
        remake_command(out, compare=compare, against=against, heatmap=chosen_digest)
    )
    report.write_text(
        "# taxons report\n\n"
        + "\n\n".join(sections)
        + f"\n\n{_platforms_markdown(shown)}"
        + f"\n\nRuns read (stores and run digests):\n\n{listing}\n\n"
        + f"Each run's digest is in `runs/`: `{remake}` makes this report again without the "
        "stores.\n"
    )
    return report
