import csv

import numpy as np
import pytest
from PIL import Image

from taxons.tools.repertoire import Repertoire
from tests.conftest import TINY_JOB, run_taxons
from tests.io.recording_test import rrd

taxons = run_taxons


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    root = tmp_path_factory.mktemp("rep")
    job = root / "tiny.toml"
    job.write_text(TINY_JOB.replace("generations = 4", "generations = 6"))
    store = root / "store"
    result = taxons("start", job, "--store", store, "--quiet", "--workers", 1)
    assert result.returncode == 0, result.stderr
    rs = root / "rs"
    result = taxons("start", job, "--store", rs, "--quiet", "--workers", 1, "--method", "rs")
    assert result.returncode == 0, result.stderr
    return store, rs


@pytest.mark.slow
def test_reaching_an_archived_frame_returns_that_policy(finished, tmp_path):
    store, _ = finished
    rep = Repertoire(store)
    for index in (0, 7, len(rep) - 1):
        result = rep.reach(rep.archive["frames"][index])
        # the same policy, or one whose frame is identical (then so is its code)
        assert np.array_equal(rep.archive["frames"][result.index], rep.archive["frames"][index])
        assert result.distance_in_code < 1e-4
    goal = tmp_path / "goal.png"
    Image.fromarray(rep.archive["frames"][7]).save(goal)
    out = taxons("reach", store, "--goal", goal, "--out", tmp_path / "r")
    assert out.returncode == 0, out.stderr
    picked = int(out.stdout.split()[1].rstrip(":"))
    assert np.array_equal(rep.archive["frames"][picked], rep.archive["frames"][7])
    # named after the goal asked for (the image's stem), not after the policy picked, so
    # that goals reached one after another keep their pairs side by side
    r = tmp_path / "r"
    said = f"final frame {r / 'reached-goal.png'}, goal {r / 'goal-goal.png'}"
    assert out.stdout.strip().endswith(said), out.stdout
    assert np.array_equal(
        np.asarray(Image.open(tmp_path / "r" / "goal-goal.png")), rep.archive["frames"][7]
    )


@pytest.mark.slow
def test_goal_position_and_evaluation(finished, tmp_path):
    store, rs = finished
    rep = Repertoire(store)
    x, y = rep.archive["positions"][3]
    assert np.array_equal(rep.goal_frame((x, y)), rep.environment.render(np.array([[x, y]]))[0])
    out = taxons("reach", store, "--goal-position", x, y, "--out", tmp_path / "r")
    assert out.returncode == 0, out.stderr
    assert "reached" in out.stdout and "from the goal" in out.stdout
    name = f"{float(str(x)):g}_{float(str(y)):g}"  # the position as given
    assert (tmp_path / "r" / f"goal-{name}.png").exists(), sorted((tmp_path / "r").iterdir())
    assert (tmp_path / "r" / f"reached-{name}.png").exists()
    result = rep.evaluate_reaching(cells=5)
    assert len(result["goals"]) <= 25 and len(result["errors"]) == len(result["goals"])
    assert np.allclose(
        result["errors"], np.linalg.norm(result["reached"] - result["goals"], axis=1)
    )
    grid = taxons("reach", store, "--evaluate", "--cells", 4, "--out", tmp_path / "e")
    assert grid.returncode == 0, grid.stderr
    assert "goals of a 4x4 grid" in grid.stdout and ", mean " in grid.stdout
    assert (tmp_path / "e" / "reach-error.png").exists()
    # methods without an autoencoder have no outcome space to reach in
    refused = taxons("reach", rs, "--goal-position", x, y)
    assert refused.returncode == 2 and "autoencoder" in refused.stderr
    neither = taxons("reach", store)
    assert neither.returncode == 2 and "exactly one" in neither.stderr


@pytest.mark.slow
def test_export_writes_what_its_readme_says(finished, tmp_path):
    store, _ = finished
    rep = Repertoire(store)
    out = tmp_path / "x"
    result = taxons("export", store, "--to", out)
    assert result.returncode == 0, result.stderr
    with open(out / "archive.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == len(rep) == 30
    assert [int(r["index"]) for r in rows] == list(range(30))
    assert float(rows[4]["x"]) == pytest.approx(float(rep.archive["positions"][4][0]))
    assert float(rows[4]["latent_9"]) == pytest.approx(float(rep.archive["latents"][4][9]))
    assert rows[0]["metric"] in ("novelty", "surprise")
    assert np.array_equal(np.load(out / "params.npy"), rep.archive["params"])
    assert len(list((out / "frames").glob("*.png"))) == 30
    frame = np.asarray(Image.open(out / "frames" / "000004.png"))
    assert np.array_equal(frame, rep.archive["frames"][4])
    sheet = np.asarray(Image.open(out / "contact_sheet.png"))
    assert sheet.shape[2] == 3 and sheet.shape[0] >= 64 * 5
    readme = (out / "README").read_text()
    for name in ("archive.csv", "params.npy", "frames/", "contact_sheet.png", "coverage.png"):
        assert name in readme and (out / name.rstrip("/")).exists()
    part = taxons("export", store, "--to", tmp_path / "p", "--generations", "2:4")
    assert part.returncode == 0 and "exported 10 policies" in part.stdout
    some = taxons("export", store, "--to", tmp_path / "s", "--indices", "3,5")
    assert some.returncode == 0 and np.load(tmp_path / "s" / "indices.npy").tolist() == [3, 5]
    bad = taxons("export", store, "--to", tmp_path / "b", "--indices", "99")
    assert bad.returncode == 2 and "no archived policy 99" in bad.stderr


@pytest.mark.slow
def test_replay_prints_the_stored_outcome_and_records_it(finished, tmp_path):
    store, _ = finished
    rep = Repertoire(store)
    recording = tmp_path / "replay.rrd"
    out = taxons("replay", store, 5, "--recording", recording)
    assert out.returncode == 0, out.stderr
    assert "the same frame and position as stored" in out.stdout
    x = rep.archive["positions"][5][0]
    assert f"{x:.4g}" in out.stdout
    assert rrd("verify", recording).returncode == 0
    printed = rrd("print", recording).stdout
    assert "/replay/world/trajectory" in printed and "/replay/final_frame" in printed
    # over the map, in a blueprint of its own (a view per frame: pixels are not world units)
    assert "/replay/world/map" in printed
    views = {
        line.split(" - ")[1]
        for line in rrd("print", "-v", recording).stdout.splitlines()
        if "@ViewBlueprint:space_origin" in line
    }
    assert len(views) == 3
    missing = taxons("replay", store, 1000)
    assert missing.returncode == 2 and "no archived policy 1000" in missing.stderr


def test_goal_frames_of_the_ant_and_the_kuka_follow_the_position():
    from taxons.envs.ant import Ant
    from taxons.envs.kuka import Kuka

    ant = Ant()
    left, right = ant.render_goal((-2.0, 0.0)), ant.render_goal((2.0, 0.0))
    blue = [np.nonzero((f[:, :, 2] > 120) & (f[:, :, 0] < 80))[1].mean() for f in (left, right)]
    assert blue[0] < 20 < 44 < blue[1]
    kuka = Kuka()
    near, far = kuka.render_goal((0.9, 0.2)), kuka.render_goal((0.4, -0.2))
    red = [np.argwhere((f[:, :, 0] > 150) & (f[:, :, 1] < 60)).mean(axis=0) for f in (near, far)]
    assert np.abs(red[0] - red[1]).max() > 5
    kuka.close()


@pytest.mark.slow
def test_replay_keeps_existing_files_and_gives_the_valid_range(finished, tmp_path):
    store, _ = finished
    kept = tmp_path / "notes.txt"
    kept.write_text("mine")
    refused = taxons("replay", store, 5, "--recording", kept)
    assert refused.returncode == 2 and "exists; use --force" in refused.stderr
    assert kept.read_text() == "mine"
    assert taxons("replay", store, 5, "--recording", kept, "--force").returncode == 0
    assert rrd("verify", kept).returncode == 0
    nowhere = taxons("replay", store, 5, "--recording", tmp_path / "no" / "r.rrd")
    (line,) = nowhere.stderr.strip().splitlines()
    assert nowhere.returncode == 2 and "no such directory" in line
    default = taxons("replay", store, 3)
    assert default.returncode == 0 and (store / "replays" / "replay-3.rrd").exists()
    assert not list(store.glob("replay*.rrd"))  # out of the run's own run*.rrd
    for index in ("-1", "30"):
        out = taxons("replay", store, index)
        assert out.returncode == 2 and "(valid indices: 0-29)" in out.stderr, out.stderr


@pytest.mark.slow
def test_export_refuses_what_would_mix_or_mean_nothing(finished, tmp_path):
    store, _ = finished
    out = tmp_path / "x"
    assert taxons("export", store, "--to", out).returncode == 0
    again = taxons("export", store, "--to", out, "--indices", "1")
    assert again.returncode == 2 and "not empty; use --force" in again.stderr
    assert len(list((out / "frames").iterdir())) == 30
    one = taxons("export", store, "--to", out, "--indices", "1", "--force")
    assert one.returncode == 0 and "exported 1 policy to" in one.stdout
    assert [p.name for p in (out / "frames").iterdir()] == ["000001.png"]
    (out / "mine.txt").write_text("x")
    theirs = taxons("export", store, "--to", out, "--force")
    assert theirs.returncode == 2 and "mine.txt" in theirs.stderr
    for span, message in (("10:2", "an empty range"), ("100:200", "generations 0-5 only")):
        bad = taxons(
            "export", store, "--to", tmp_path / span.replace(":", "-"), "--generations", span
        )
        assert bad.returncode == 2 and message in bad.stderr


@pytest.mark.slow
def test_reach_names_impossible_goals_and_what_it_did_to_an_image(finished, tmp_path):
    store, _ = finished
    outside = taxons("reach", store, "--goal-position", 5000, -3, "--out", tmp_path / "r")
    assert outside.returncode == 2 and "outside the environment's bounds" in outside.stderr
    assert not (tmp_path / "r").exists()
    with pytest.raises(ValueError, match="outside the environment's bounds"):
        Repertoire(store).goal_frame((5000, -3))  # a script is told the same
    goal = tmp_path / "grey.png"
    Image.fromarray(np.full((32, 48), 200, np.uint8)).save(goal)
    out = taxons("reach", store, "--goal", goal, "--out", tmp_path / "g")
    assert out.returncode == 0, out.stderr
    notes = out.stderr.strip().splitlines()
    assert "a L image, converted to RGB" in notes[0]
    assert "48x32 pixels, resized" in notes[1] and "stretched" in notes[1]
    at = taxons("reach", store, "--goal-position", 100, 500, "--out", tmp_path / "p")
    assert at.returncode == 0 and " from the goal;" in at.stdout


@pytest.mark.slow
@pytest.mark.parametrize(
    "damage, message",
    [
        (lambda c: (c / "state.npz").unlink(), "no checkpoint"),
        (lambda c: (c / "state.npz").write_bytes(b"PK\x03\x04 cut"), "unreadable checkpoint"),
        (lambda c: next(c.glob("autoencoder-*.pt")).write_bytes(b"torn"), "autoencoder"),
    ],
)
def test_reach_without_a_readable_checkpoint_says_so_and_makes_nothing(
    finished, tmp_path, damage, message
):
    import shutil

    store = tmp_path / "copy"
    shutil.copytree(finished[0], store)
    damage(store / "checkpoint")
    for args in (["--goal-position", 100, 500], ["--evaluate"]):
        result = taxons("reach", store, *args)
        assert result.returncode == 2 and message in result.stderr, result.stderr
        assert len(result.stderr.strip().splitlines()) == 1 and "Traceback" not in result.stderr
        assert not (store / "reach").exists()
