"""A report's words: its tables in markdown and CSV, the notes on what a test can show with
so few seeds, and the platforms the runs ran on."""

from __future__ import annotations

import csv
import io
import json
import math
from collections import defaultdict
from pathlib import Path

from taxons.io.digest import RunResult
from taxons.io.figures import display_name
from taxons.tools.report.statistics import smallest_p, tested
from taxons.util.provenance import describe as describe_provenance

__all__ = [
    "coverage_markdown",
    "fmt",
    "markdown_tables",
    "paper_markdown",
    "pfmt",
    "platforms_markdown",
    "seeds_markdown",
    "tests_markdown",
    "write_csv",
]


def fmt(value: float, digits: int = 2) -> str:
    return "" if isinstance(value, float) and math.isnan(value) else f"{value:.{digits}f}"


def pfmt(value: float) -> str:
    return "n/a" if math.isnan(value) else f"{value:.3g}"


def write_csv(path: Path, rows: list[dict], fields: list[str]) -> None:
    # One rule for every float: printf's %.6g, 6 significant digits with trailing zeros dropped,
    # so float sums do not print as 0.8200000000000001 and an integral float (a Mann-Whitney U
    # of 3.0) prints as 3, whatever the data. Any CSV reader parses either form.
    def tidy(value):
        return f"{value:.6g}" if isinstance(value, float) else value

    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=fields)
        writer.writeheader()
        writer.writerows({k: tidy(v) for k, v in row.items()} for row in rows)


def seeds_markdown(group: str, methods: list[str], rows: list[dict], note: str) -> str:
    out = io.StringIO()
    out.write(f"Final coverage (%) of `{group}` per seed, {note}\n\n")
    out.write("| seed | " + " | ".join(methods) + " |\n")
    out.write("| ---: | " + " | ".join("---:" for _ in methods) + " |\n")
    for row in rows:
        cells = [fmt(row[m]) if m in row else "" for m in methods]
        out.write(f"| {row['seed']} | " + " | ".join(cells) + " |\n")
    return out.getvalue()


def listed(items: list[str]) -> str:
    return items[0] if len(items) == 1 else ", ".join(items[:-1]) + " and " + items[-1]


def markdown_tables(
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
    """A group's coverage table and its tests, in markdown, each with the notes that say what
    it counts and what it can show."""
    coverage = coverage_markdown(group, table, note, generations, budget, ceiling, longest)
    return coverage, tests_markdown(group, table, pairs, note, against)


def coverage_markdown(
    group: str,
    table: list[dict],
    note: str,
    generations: int = 0,
    budget: int | None = None,
    ceiling: float | None = None,
    longest: int = 0,
) -> str:
    """The coverage table, the methods' order, and notes on runs of several budgets, a budget
    below the paper's and the ceiling a small archive sets."""
    out = io.StringIO()
    out.write(f"Final coverage (%) of `{group}` {note}\n\n")
    out.write("| method | seeds | mean | std | median | uniformity | paper, full budget |\n")
    out.write("| --- | ---: | ---: | ---: | ---: | ---: | ---: |\n")
    for row in table:
        out.write(
            f"| {row['method']} | {row['seeds']} | {fmt(row['mean'])} | {fmt(row['std'])} | "
            f"{fmt(row['median'])} | {fmt(row['uniformity_mean'], 3)} | {fmt(row['paper'])} |\n"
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
            f"\nNo run here can exceed {fmt(ceiling)} %: an archive can fill at most one cell "
            "per policy it holds.\n"
        )
    return out.getvalue()


def tests_markdown(
    group: str, table: list[dict], pairs: list[dict], note: str, against: str | None = None
) -> str:
    """The pairwise tests' table, after the notes on the smallest p its seeds allow."""
    family = "all pairs" if against is None else f"the pairs with {against}"
    head = (
        f"Pairwise two-sided Mann-Whitney U tests on the final coverage of `{group}` {note}, "
        f"p-values adjusted with Holm's method over {family} (n/a: fewer than 2 seeds)\n\n"
    )
    head += _power_notes(table, against)
    if len(table) < 2:
        return f"No tests in `{group}`: one method, nothing to test it against.\n"
    rows = ["| methods | U | p | p (Holm) |\n| --- | ---: | ---: | ---: |\n"]
    for p in pairs:
        rows.append(
            f"| {p['a']} vs {p['b']} | {fmt(p['U'], 1)} | {pfmt(p['p'])} | {pfmt(p['p_holm'])} |\n"
        )
    return head + "".join(rows)


def _power_notes(table: list[dict], against: str | None) -> str:
    """What the tests can show whatever the data: the smallest p of the thinnest tested pair,
    and the floor Holm's adjustment sets over a large family."""
    # a method with one seed is tested against nothing (n/a), and the bound falls with the
    # seeds on both sides, so the weakest bound is that of the thinnest pair that is tested
    seeds = {row["method"]: row["seeds"] for row in table}
    pairs = [(a, b) for a, b in tested(seeds, against) if min(seeds[a], seeds[b]) >= 2]
    if not pairs:
        return ""
    bound = {pair: smallest_p(seeds[pair[0]], seeds[pair[1]]) for pair in pairs}
    n, m = sorted(seeds[side] for side in max(pairs, key=bound.get))
    out = ""
    if n < 5:
        weak = [f"{a} vs {b}" for a, b in pairs if bound[(a, b)] >= 0.05]
        if not weak:
            limit = ", before Holm's adjustment over the pairs"
        else:
            who = "these tests" if len(weak) == len(pairs) else listed(weak)
            limit = f": {who} cannot show a difference at 0.05, whatever the data"
        sides = f"{n} seeds a side" if n == m else f"{n} seeds against {m}"
        out += (
            f"With {sides} the smallest two-sided p the test can give is "
            f"{max(bound.values()):.3g}{limit}.\n\n"
        )
    # Holm multiplies the smallest p by the number of pairs, so a large family can put
    # every pair out of reach even where each pair alone could reach 0.05
    best = len(pairs) * min(bound.values())
    if len(pairs) > 1 and best >= 0.05:
        hint = (
            ""
            if against is not None
            else "; `--against METHOD` tests one method against the others only"
        )
        out += (
            f"Holm's adjustment over {len(pairs)} pairs multiplies the smallest p by "
            f"{len(pairs)}: after it no pair can fall below {min(best, 1.0):.3g}, whatever "
            f"the data{hint}.\n\n"
        )
    return out


def paper_markdown(group: str, rows: list[dict], note: str) -> str:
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
        means = f"{fmt(r['mean_a'])} vs {fmt(r['mean_b'])}"
        out.write(
            f"| {names} | {r['paper']} | {pfmt(r['paper_p'])} | {means} | {r['seeds']} | "
            f"{fmt(r['U'], 1)} | {pfmt(r['p'])} | {pfmt(r['p_holm'])} | {r['reproduced']} |\n"
        )
    return out.getvalue()


def platforms_markdown(runs: list[RunResult]) -> str:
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
