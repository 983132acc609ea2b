import numpy as np
import pytest

from taxons.core.coverage import uniformity
from taxons.tools.report import holm
from taxons.tools.report.rendering import markdown_tables, write_csv
from taxons.tools.report.statistics import smallest_p


def test_holm_step_down():
    # sorted: 0.005*4 = 0.02, 0.01*3 = 0.03, 0.03*2 = 0.06, 0.04*1 = 0.04 -> made monotone
    assert holm([0.01, 0.04, 0.03, 0.005]) == pytest.approx([0.03, 0.06, 0.06, 0.02])
    assert holm([0.5, 0.9]) == pytest.approx([1.0, 1.0])  # capped at 1
    out = holm([0.02, float("nan"), 0.01])
    assert np.isnan(out[1]) and out[0] == pytest.approx(0.02) and out[2] == pytest.approx(0.02)


def test_holm_is_not_sidak():
    p = np.array([0.01, 0.02, 0.03])
    sidak = 1 - (1 - p) ** 3
    assert not np.allclose(holm(p.tolist()), sidak)
    assert holm(p.tolist()) == pytest.approx([0.03, 0.04, 0.04])


def test_uniformity_extremes():
    bounds = np.array([[0.0, 1.0], [0.0, 1.0]])
    centres = (np.stack(np.meshgrid(np.arange(10), np.arange(10)), -1).reshape(-1, 2) + 0.5) / 10
    assert uniformity(centres, bounds, grid=10) == pytest.approx(1.0)
    piled = np.full((100, 2), 0.55)
    assert uniformity(piled, bounds, grid=10) < 0.1
    half = centres[centres[:, 0] < 0.5]
    assert 0.1 < uniformity(half, bounds, grid=10) < 0.9
    assert np.isnan(uniformity(piled, None))


def test_csv_floats_follow_one_rule(tmp_path):
    # %.6g for every float: an integral float is written as an integer, float noise is cut, and
    # ints and strings pass through as they are
    rows = [{"a": 3.0, "b": 0.1 + 0.2, "c": 2, "d": "nt"}, {"a": 12.5, "b": 1e-7, "c": 0, "d": ""}]
    write_csv(tmp_path / "t.csv", rows, ["a", "b", "c", "d"])
    lines = (tmp_path / "t.csv").read_text().splitlines()
    assert lines == ["a,b,c,d", "3,0.3,2,nt", "12.5,1e-07,0,"]


def test_smallest_mann_whitney_p():
    from scipy.stats import mannwhitneyu

    for n in (2, 3, 5):
        separated = mannwhitneyu(range(n), range(10, 10 + n), alternative="two-sided").pvalue
        assert smallest_p(n) == pytest.approx(separated)
    for n, m in ((2, 5), (3, 5), (5, 2)):
        separated = mannwhitneyu(range(n), range(10, 10 + m), alternative="two-sided").pvalue
        assert smallest_p(n, m) == pytest.approx(separated)


def test_seed_bound_names_the_thinnest_tested_pair():
    # a one-seed method is n/a in every pair, so it must not set the bound the note states
    table = [_row("taxons", 2), _row("nt", 2), _row("taxo-n", 1)]
    _, tests = markdown_tables("ant", table, [], "after 4 generations")
    assert "With 2 seeds a side the smallest two-sided p the test can give is 0.333" in tests
    _, alone = markdown_tables("ant", [_row("ns", 1)], [], "after 4 generations")
    assert "a side" not in alone
    # one tested method is no pair at all
    _, single = markdown_tables("ant", [_row("ns", 3), _row("nt", 1)], [], "after 4 generations")
    assert "smallest" not in single


def _row(method, seeds):
    stats = dict(mean=1.0, std=0.0, median=1.0, uniformity_mean=0.5, paper=float("nan"))
    return {"method": method, "seeds": seeds, **stats}


def test_seed_bound_follows_both_sides_of_a_pair():
    # 2 seeds against 5 allow p = 2 / C(7, 2) = 0.0952, not the 0.333 of 2 against 2; and the
    # pairs of 5 against 5 (0.0079) are not among those that cannot reach 0.05
    table = [_row("taxons", 5), _row("taxo-n", 2), _row("nt", 5), _row("taxo-s", 1)]
    _, tests = markdown_tables("ant", table, [], "after 4 generations")
    assert (
        "With 2 seeds against 5 the smallest two-sided p the test can give is 0.0952: "
        "taxons vs taxo-n and taxo-n vs nt cannot show a difference at 0.05, whatever the data."
    ) in tests
    assert "these tests" not in tests and "a side" not in tests


def test_holm_floor_over_a_large_family_is_stated():
    # five methods at 5 seeds: each pair alone reaches 0.0079, but Holm over 10 pairs
    # multiplies the smallest by 10, so nothing can fall below 0.05
    table = [_row(m, 5) for m in ("taxons", "taxo-n", "taxo-s", "nt", "ns")]
    _, tests = markdown_tables("ant", table, [], "after 4 generations")
    assert "over all pairs" in tests
    assert "Holm's adjustment over 10 pairs multiplies the smallest p by 10" in tests
    assert "no pair can fall below 0.0794" in tests and "--against METHOD" in tests
    # TAXONS against the four others: 4 x 0.0079 = 0.032, within reach
    _, against = markdown_tables("ant", table, [], "after 4 generations", against="taxons")
    assert "over the pairs with taxons" in against and "Holm's adjustment over" not in against
    # three methods: 3 x 0.0079 = 0.024, no sentence either
    _, three = markdown_tables("ant", table[2:], [], "after 4 generations")
    assert "Holm's adjustment over" not in three


def test_against_tests_one_method_against_the_others(tmp_path):

    from taxons.io.digest import save_digest
    from taxons.tools.report import ReportError, holm, write_report

    digests = tmp_path / "digests"
    digests.mkdir()
    for k, m in enumerate(("taxons", "nt", "ns")):
        for s in (0, 1, 2):
            r = _run(tmp_path, m, s, data_seed=10 * k + s)  # each method its own data
            save_digest(r, digests / r.digest_name)
    every = tmp_path / "every"
    write_report(sorted(digests.iterdir()), every)
    rows = (every / "maze-tests.csv").read_text().splitlines()
    assert [line.split(",")[:2] for line in rows[1:]] == [
        ["taxons", "nt"],
        ["taxons", "ns"],
        ["nt", "ns"],
    ]
    one = tmp_path / "one"
    write_report(sorted(digests.iterdir()), one, against="nt")
    kept = [line.split(",") for line in (one / "maze-tests.csv").read_text().splitlines()[1:]]
    assert [r[:2] for r in kept] == [["taxons", "nt"], ["nt", "ns"]]
    # the same raw p as in the full family, adjusted over the two pairs only
    raw = {tuple(r[:2]): float(r[3]) for r in (line.split(",") for line in rows[1:])}
    assert [float(r[3]) for r in kept] == pytest.approx([raw[("taxons", "nt")], raw[("nt", "ns")]])
    assert [float(r[4]) for r in kept] == pytest.approx(holm([float(r[3]) for r in kept]), rel=1e-5)
    # a name that is no method of the report is refused before anything is written
    before = {p.name: p.read_bytes() for p in one.iterdir() if p.is_file()}
    with pytest.raises(
        ReportError, match=r"--against taxo-s: not a method of maze \(its methods: ns, nt, taxons\)"
    ):
        write_report(sorted(digests.iterdir()), one, against="taxo-s")
    assert {p.name: p.read_bytes() for p in one.iterdir() if p.is_file()} == before
    with pytest.raises(ReportError, match="--against"):
        write_report(sorted(digests.iterdir()), tmp_path / "new", against="taxo-s")
    assert not (tmp_path / "new").exists()


def _run(tmp_path, method="taxons", seed=0, generations=6, *, data_seed=None, group="maze"):
    from taxons.io.digest import RunResult

    rng = np.random.default_rng(seed if data_seed is None else data_seed)
    positions = rng.uniform(0, 600, size=(5 * generations, 2))
    return RunResult(
        store=tmp_path / f"{method}-{seed}",
        group=group,
        environment="maze",
        method=method,
        seed=seed,
        archive_size=np.arange(1, generations + 1, dtype=np.int64) * 5,
        coverage=np.sort(rng.uniform(0, 60, size=generations)),
        positions=positions,
        archive_generation=np.repeat(np.arange(generations), 5),
        bounds=np.array([[0.0, 600.0], [0.0, 600.0]]),
        grid=50,
        # a digest's job text names its run (the report checks that they agree)
        job_toml=f'name = "{group}"\nseed = {seed}\nmethod = "{method}"\n',
    )


def test_digest_keeps_every_field_exactly(tmp_path):
    from taxons.io.digest import load_digest, save_digest

    run = _run(tmp_path)
    path = tmp_path / run.digest_name
    save_digest(run, path)
    back = load_digest(path)
    assert back.store == path
    for field in ("group", "environment", "method", "seed", "grid", "job_toml"):
        assert getattr(back, field) == getattr(run, field)
    for field in ("archive_size", "coverage", "positions", "archive_generation", "bounds"):
        a, b = getattr(run, field), getattr(back, field)
        assert a.dtype == b.dtype and np.array_equal(a, b), field


@pytest.mark.parametrize(
    "content, message",
    [(b"not a zip", "not a readable run digest"), (None, "version 99")],
)
def test_unreadable_digest_is_named(tmp_path, content, message):
    from taxons.io.digest import DigestError, load_digest, save_digest

    path = tmp_path / "x.run.npz"
    if content is None:  # a digest from a newer taxons
        save_digest(_run(tmp_path), path)
        with np.load(path) as d:
            fields = dict(d)
        fields["version"] = np.int64(99)
        with open(path, "wb") as f:
            np.savez(f, **fields)
    else:
        path.write_bytes(content)
    with pytest.raises(DigestError, match=message) as info:
        load_digest(path)
    assert str(path) in str(info.value)


def test_report_from_digests_alone_keeps_only_its_runs(tmp_path):
    from taxons.io.digest import save_digest
    from taxons.tools.report import ReportError, find_stores, write_report

    first = tmp_path / "first"
    first.mkdir()
    runs = [_run(tmp_path, m, s) for m in ("taxons", "nt") for s in (0, 1, 2)]
    for r in runs:
        save_digest(r, first / r.digest_name)
    out = tmp_path / "out"
    write_report(find_stores([first]), out)
    assert sorted(p.name for p in (out / "runs").iterdir()) == sorted(r.digest_name for r in runs)
    table = (out / "maze-table.csv").read_text()
    # made again from its own runs/ into the same directory: the same tables
    write_report(find_stores([out / "runs"]), out)
    assert (out / "maze-table.csv").read_text() == table
    # a smaller report into the same directory drops the digests it did not read
    write_report([first / runs[0].digest_name, first / runs[3].digest_name], out)
    assert len(list((out / "runs").iterdir())) == 2
    # the same run twice (two copies of one digest) is refused before anything is written
    twice = tmp_path / "twice"
    twice.mkdir()
    save_digest(runs[0], twice / runs[0].digest_name)
    with pytest.raises(ReportError, match="the same run twice"):
        write_report([first / runs[0].digest_name, twice / runs[0].digest_name], tmp_path / "new")
    assert not (tmp_path / "new").exists()


def test_the_table_names_the_ceiling_a_small_archive_sets(tmp_path):
    from dataclasses import replace

    from taxons.io.digest import save_digest
    from taxons.tools.report import write_report

    runs = [_run(tmp_path, m, s) for m in ("taxons", "nt") for s in (0, 1)]
    small, large = tmp_path / "small", tmp_path / "large"
    for where, grid in ((small, 50), (large, 5)):
        where.mkdir()
        for r in runs:
            save_digest(replace(r, grid=grid), where / r.digest_name)
    # 30 archived policies in 50 x 50 cells: at most 1.2 % can be covered
    write_report(sorted(small.iterdir()), tmp_path / "out-small")
    table = (tmp_path / "out-small" / "maze-table.md").read_text()
    assert "No run here can exceed 1.20 %" in table
    # 30 policies in 5 x 5 cells: the archive is no bound
    write_report(sorted(large.iterdir()), tmp_path / "out-large")
    assert "can exceed" not in (tmp_path / "out-large" / "maze-table.md").read_text()


def test_a_comparison_of_two_budgets_is_made_at_the_shorter_one(tmp_path, monkeypatch):
    import taxons.tools.report as report
    import taxons.tools.report.make as make
    from taxons.io.digest import save_digest

    drawn = {}
    monkeypatch.setattr(make, "heatmap_figure", lambda **kwargs: drawn.update(kwargs))
    screen = [
        _run(tmp_path, m, s, generations=4, group="screen")
        for m in ("nt", "taxons")
        for s in (0, 1, 2)
    ]
    full = [_run(tmp_path, m, s, generations=10) for m in ("nt", "taxons") for s in (0, 1, 2)]
    for r in screen + full:
        save_digest(r, tmp_path / r.digest_name)
    out = tmp_path / "out"
    report.write_report(sorted(tmp_path.glob("*.run.npz")), out, compare="both")
    table = (out / "both-table.md").read_text()
    assert "Some of these runs went on to 10 generations" in table
    assert "count every run at 4" in table
    rows = {
        line.split(",")[0]: float(line.split(",")[2])
        for line in (out / "both-table.csv").read_text().splitlines()[1:]
    }
    # each row's mean is its runs' coverage at generation 4, the longer runs' included
    for label, runs in (("maze:taxons", full[3:]), ("screen:nt", screen[:3])):
        assert rows[label] == pytest.approx(np.mean([r.coverage[3] for r in runs]), abs=1e-4)
    # the heatmap: TAXONS's median run (by a row's method, job:taxons), its archive at
    # generation 4, whichever budget it ran
    taxons = sorted(full[3:] + screen[3:], key=lambda r: r.coverage[3])
    median = taxons[(len(taxons) - 1) // 2]
    assert f"TAXONS ({median.group}) seed {median.seed} after 4 generations" in drawn["title"]
    assert f"coverage {median.coverage[3]:.1f}%" in drawn["title"]
    assert np.array_equal(drawn["positions"], median.positions[:20])


def test_a_report_at_a_chosen_generation_cuts_every_run_and_its_digest(tmp_path):
    from taxons.io.digest import load_digest, save_digest
    from taxons.tools.report import find_stores, write_report

    src = tmp_path / "src"
    src.mkdir()
    runs = [_run(tmp_path, m, s, generations=10) for m in ("taxons", "nt") for s in (0, 1, 2)]
    for r in runs:
        save_digest(r, src / r.digest_name)
    before = {p.name: p.read_bytes() for p in src.iterdir()}
    out = tmp_path / "out"
    write_report(find_stores([src]), out, at=4)
    rows = {
        line.split(",")[0]: float(line.split(",")[2])
        for line in (out / "maze-table.csv").read_text().splitlines()[1:]
    }
    assert rows["taxons"] == pytest.approx(np.mean([r.coverage[3] for r in runs[:3]]), abs=1e-4)
    assert "after 4 generations" in (out / "maze-table.md").read_text()
    for r in runs:
        cut = load_digest(out / "runs" / r.digest_name)
        assert cut.generations == 4 and np.array_equal(cut.coverage, r.coverage[:4])
        assert np.array_equal(cut.positions, r.positions[:20])
        assert cut.archive_generation.max() == 3
    # the inputs are as they were, and a report made from the cut digests is this one
    assert {p.name: p.read_bytes() for p in src.iterdir()} == before
    table = (out / "maze-table.csv").read_text()
    write_report(find_stores([out / "runs"]), tmp_path / "again")
    assert (tmp_path / "again" / "maze-table.csv").read_text() == table


def test_a_report_at_a_generation_some_run_lacks_is_refused(tmp_path):
    from taxons.io.digest import save_digest
    from taxons.tools.report import ReportError, find_stores, write_report

    src = tmp_path / "src"
    src.mkdir()
    for r in (_run(tmp_path, "taxons", 0, generations=10), _run(tmp_path, "nt", 0, generations=6)):
        save_digest(r, src / r.digest_name)
    with pytest.raises(ReportError, match=r"--at 8: .*maze-nt-seed-0.run.npz has 6 generations"):
        write_report(find_stores([src]), tmp_path / "out", at=8)
    assert not (tmp_path / "out").exists()
    # a report's own longer digests would be overwritten by their cut: refused, left whole
    write_report(find_stores([src]), tmp_path / "full")
    kept = {p.name: p.read_bytes() for p in (tmp_path / "full" / "runs").iterdir()}
    with pytest.raises(ReportError, match="this report's own digest, of 10 generations"):
        write_report(find_stores([tmp_path / "full" / "runs"]), tmp_path / "full", at=6)
    assert {p.name: p.read_bytes() for p in (tmp_path / "full" / "runs").iterdir()} == kept
    # from the command line: one message naming the run, exit code 2, nothing written
    from click.testing import CliRunner

    from taxons.cli import main

    result = CliRunner().invoke(
        main, ["report", str(src), "--out", str(tmp_path / "c"), "--at", "8"]
    )
    assert result.exit_code == 2 and "has 6 generations, fewer than 8" in result.output
    assert not (tmp_path / "c").exists()
    result = CliRunner().invoke(
        main, ["report", str(src), "--out", str(tmp_path / "c"), "--at", "6"]
    )
    assert result.exit_code == 0, result.output
    assert "after 6 generations" in (tmp_path / "c" / "maze-table.md").read_text()


def test_a_report_names_the_command_that_makes_it_again(tmp_path, monkeypatch):
    import re
    import shlex
    from pathlib import Path

    from click.testing import CliRunner

    from taxons.cli import main
    from taxons.io.digest import save_digest
    from taxons.tools.report import write_report

    src = tmp_path / "src"
    src.mkdir()
    for k, m in enumerate(("taxons", "nt", "ns")):
        for s in (0, 1, 2):
            r = _run(tmp_path, m, s, data_seed=10 * k + s)
            save_digest(r, src / r.digest_name)
    monkeypatch.chdir(tmp_path)
    heat = src / "maze-nt-seed-1.run.npz"
    write_report(sorted(src.iterdir()), Path("first"), against="nt", heatmap=heat)
    last = (tmp_path / "first" / "report.md").read_text().rstrip("\n").rsplit("\n", 1)[-1]
    command = re.search(r"`(taxons report [^`]*)` makes this report again", last).group(1)
    args = shlex.split(command)
    assert args == [
        "taxons", "report", "first/runs", "--out", "DIR", "--against", "nt",
        "--heatmap", "first/runs/maze-nt-seed-1.run.npz",
    ]  # fmt: skip
    result = CliRunner().invoke(main, [a.replace("DIR", "again") for a in args[1:]])
    assert result.exit_code == 0, result.output
    for name in ("maze-table.md", "maze-tests.md", "maze-seeds.md", "maze-heatmap.png"):
        assert (tmp_path / "again" / name).read_bytes() == (tmp_path / "first" / name).read_bytes()
    # a comparison names its group, so that its rows are job:method again
    write_report(sorted(src.iterdir()), Path("cmp"), compare="variants")
    assert "--compare variants" in (tmp_path / "cmp" / "report.md").read_text()


def test_a_report_does_not_depend_on_the_order_its_runs_are_given_in(tmp_path):
    from taxons.io.digest import save_digest
    from taxons.tools.report import write_report

    src = tmp_path / "src"
    src.mkdir()
    for m in ("taxons", "nt"):
        for s in (0, 1, 2, 10):
            r = _run(tmp_path, m, s)
            save_digest(r, src / r.digest_name)
    given = sorted(src.iterdir())
    write_report(given, tmp_path / "a")
    write_report(given[::-1], tmp_path / "b")
    a, b = ((tmp_path / d / "report.md").read_text() for d in "ab")
    assert a.split("\nRuns read")[0] == b.split("\nRuns read")[0]
    # seeds in their numeric order, 10 last
    assert "maze nt seed 2, maze nt seed 10, maze taxons seed 0" in a


def test_the_paper_comparisons_say_which_findings_reproduce(tmp_path):
    from taxons.io.digest import save_digest
    from taxons.tools.report import write_report

    digests = tmp_path / "digests"
    digests.mkdir()
    # on the maze the paper finds TAXONS above NT and RS, NS above TAXONS, TAXO-N alike
    level = {"taxons": 50.0, "nt": 60.0, "ns": 70.0, "rs": 10.0, "taxo-n": 50.0}
    for m, cov in level.items():
        for s in range(5):
            r = _run(tmp_path, m, s)
            r.coverage[-1] = cov + s * 0.1 + (0.05 if m == "taxo-n" else 0.0)
            save_digest(r, digests / r.digest_name)
    write_report(sorted(digests.iterdir()), tmp_path / "out")
    rows = {
        (line.split(",")[0], line.split(",")[2]): line.split(",")
        for line in (tmp_path / "out" / "maze-paper.csv").read_text().splitlines()[1:]
    }
    verdict = {pair: row[-1] for pair, row in rows.items()}
    assert verdict == {
        ("taxons", "nt"): "no",
        ("taxons", "pns"): "n/a",
        ("taxons", "rns"): "n/a",
        ("taxons", "rs"): "yes",
        ("ns", "taxons"): "yes",
        ("taxo-s", "taxons"): "n/a",
        ("taxo-n", "taxons"): "yes",
    }
    assert "the paper's comparisons" in (tmp_path / "out" / "report.md").read_text()


def test_runs_of_mixed_length_say_in_the_curve_where_the_tables_count(tmp_path, saved_figures):
    from taxons.io.digest import save_digest
    from taxons.tools.report import write_report

    drawn = saved_figures
    runs = [_run(tmp_path, "taxons", s, generations=12) for s in (0, 1)]
    runs += [_run(tmp_path, "nt", s, generations=5) for s in (0, 1)]
    for r in runs:
        save_digest(r, tmp_path / r.digest_name)
    write_report(sorted(tmp_path.glob("*.run.npz")), tmp_path / "out")
    axes = drawn["maze-coverage.png"].axes[0]
    # it had said "coverage over 12 generations" over a table "after 5 generations"
    assert "up to 12 generations; the tables count at 5 (dotted)" in axes.get_title()
    (marked,) = [line for line in axes.get_lines() if line.get_linestyle() == ":"]
    assert marked.get_xdata()[0] == 25  # the archive's size after generation 5
    assert "after 5 generations" in (tmp_path / "out" / "maze-table.md").read_text()


def test_the_paper_s_figures_are_marked_only_beside_runs_at_its_budget(tmp_path, saved_figures):
    # at 6 generations the paper's stars at 1000 (66 % and 73 %) squashed the boxes flat
    from dataclasses import replace

    from taxons.io.digest import save_digest
    from taxons.tools.report import write_report

    drawn = saved_figures
    short = [_run(tmp_path, m, s) for m in ("taxons", "ns") for s in (0, 1)]
    (tmp_path / "short").mkdir()
    for r in short:
        save_digest(r, tmp_path / "short" / r.digest_name)
    write_report(sorted((tmp_path / "short").iterdir()), tmp_path / "out-short")
    axes = drawn["maze-final.png"].axes[0]
    assert not [c for c in axes.collections if c.get_label().startswith("the paper's figure")]
    assert any("are not marked" in t.get_text() for t in axes.texts)
    full = tmp_path / "full"
    full.mkdir()
    for r in short:
        long = replace(
            r,
            archive_size=np.arange(1, 1001, dtype=np.int64) * 5,
            coverage=np.linspace(0, r.coverage[-1], 1000),
            positions=np.resize(r.positions, (5000, 2)),
            archive_generation=np.repeat(np.arange(1000), 5),
        )
        save_digest(long, full / r.digest_name)
    write_report(sorted(full.iterdir()), tmp_path / "out-full")
    axes = drawn["maze-final.png"].axes[0]
    (stars,) = [c for c in axes.collections if c.get_label().startswith("the paper's figure")]
    assert len(stars.get_offsets()) == 2  # TAXONS's and NS's


def test_a_one_method_report_says_it_has_no_tests(tmp_path):
    from taxons.io.digest import save_digest
    from taxons.tools.report import write_report

    for s in (0, 1, 2):
        r = _run(tmp_path, "taxons", s)
        save_digest(r, tmp_path / r.digest_name)
    report = write_report(sorted(tmp_path.glob("*.run.npz")), tmp_path / "out")
    tests = (tmp_path / "out" / "maze-tests.md").read_text()
    assert tests == "No tests in `maze`: one method, nothing to test it against.\n"
    assert "| methods | U |" not in report.read_text()
