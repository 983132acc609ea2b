"""A report's numbers: the paper's figures, each method's final coverage and uniformity, the
pairwise Mann-Whitney tests with Holm's adjustment, and the paper's stated comparisons held
against the runs."""

from __future__ import annotations

import math
from collections import defaultdict
from itertools import combinations

import numpy as np

from taxons.core.coverage import uniformity
from taxons.core.methods import METHODS
from taxons.io.digest import RunResult

__all__ = [
    "PAPER_BUDGET",
    "PAPER_COMPARISONS",
    "PAPER_FINAL_COVERAGE",
    "archive_at",
    "coverage_rows",
    "final",
    "group_tables",
    "holm",
    "method_order",
    "pairwise_tests",
    "paper_comparisons",
    "seed_rows",
    "smallest_p",
    "tested",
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


def smallest_p(n: int, m: int | None = None) -> float:
    """The smallest two-sided exact Mann-Whitney p with n runs on one side and m (n unless
    given) on the other (complete separation): 2 / C(n + m, n)."""
    m = n if m is None else m
    return min(1.0, 2.0 / math.comb(n + m, n))


def method_order(methods) -> list[str]:
    return [m for m in METHODS if m in methods] + sorted(set(methods) - set(METHODS))


def archive_at(run: RunResult, generations: int) -> np.ndarray:
    """The final positions of ``run``'s archive after ``generations``."""
    return run.positions[run.archive_generation < generations]


def final(run: RunResult, generations: int) -> tuple[float, float]:
    """Coverage and uniformity of ``run``'s archive after ``generations``."""
    cov = float(run.coverage[generations - 1])
    return cov, uniformity(archive_at(run, generations), run.bounds, run.grid)


def tested(methods, against: str | None):
    """The pairs a report tests: every pair, or with ``against`` those with that method only."""
    return [(a, b) for a, b in combinations(methods, 2) if against is None or against in (a, b)]


def coverage_rows(methods: list[str], finals: dict, environment: str) -> list[dict]:
    """One row per method: seeds, mean, std, median final coverage, mean uniformity, and the
    paper's figure where it gives one."""
    paper = PAPER_FINAL_COVERAGE.get(environment, {})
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
    return table


def pairwise_tests(methods: list[str], finals: dict, against: str | None) -> list[dict]:
    """Two-sided Mann-Whitney U of every tested pair (:func:`tested`) on final coverage, with
    Holm's adjustment over them; NaN where a side has fewer than 2 seeds."""
    from scipy.stats import mannwhitneyu

    pairs = []
    for a, b in tested(methods, against):
        x = [c for c, _ in finals[a]]
        y = [c for c, _ in finals[b]]
        if len(x) >= 2 and len(y) >= 2:
            result = mannwhitneyu(x, y, alternative="two-sided")
            pairs.append({"a": a, "b": b, "U": float(result.statistic), "p": float(result.pvalue)})
        else:
            pairs.append({"a": a, "b": b, "U": float("nan"), "p": float("nan")})
    for pair, adjusted in zip(pairs, holm([p["p"] for p in pairs]), strict=True):
        pair["p_holm"] = adjusted
    return pairs


def group_tables(group: str, runs: list[RunResult], generations: int, against: str | None = None):
    """A group's methods (in the paper's order), its runs by method, each run's final
    coverage and uniformity after ``generations``, the coverage table and the tests."""
    by_method: dict[str, list[RunResult]] = defaultdict(list)
    for r in runs:
        by_method[r.method].append(r)
    methods = method_order(by_method)
    finals = {m: [final(r, generations) for r in by_method[m]] for m in methods}
    table = coverage_rows(methods, finals, runs[0].environment)
    return methods, by_method, finals, table, pairwise_tests(methods, finals, against)


def seed_rows(methods: list[str], by_method, finals) -> list[dict]:
    """One row per seed: each method's final coverage on it (blank where it has no run)."""
    rows: dict[int, dict] = {}
    for m in methods:
        for run, (cov, _) in zip(by_method[m], finals[m], strict=True):
            rows.setdefault(run.seed, {"seed": run.seed})[m] = cov
    return [rows[seed] for seed in sorted(rows)]


def paper_comparisons(environment: str, finals: dict) -> list[dict]:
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
