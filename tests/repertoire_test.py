import csv

import numpy as np
import pytest
from PIL import Image

from taxons.repertoire import Repertoire
from tests.conftest import TINY_JOB, run_taxons
from tests.recording_test import rrd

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
    assert (tmp_path / "r" / f"reached-{picked}.png").exists()


@pytest.mark.slow
def test_goal_position_and_evaluation(finished, tmp_path):
    store, rs = finished
    rep = Repertoire(store)
    x, y = rep.archive["positions"][3]
    assert np.array_equal(rep.goal_frame((x, y)), rep.environment.render(np.array([[x, y]]))[0])
    out = taxons("reach", store, "--goal-position", x, y, "--out", tmp_path / "r")
    assert out.returncode == 0, out.stderr and "reached" in out.stdout
    result = rep.evaluate_reaching(cells=5)
    assert len(result["goals"]) <= 25 and len(result["errors"]) == len(result["goals"])
    assert np.allclose(
        result["errors"], np.linalg.norm(result["reached"] - result["goals"], axis=1)
    )
    grid = taxons("reach", store, "--evaluate", "--cells", 4, "--out", tmp_path / "e")
    assert grid.returncode == 0 and "mean distance" in grid.stdout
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
    assert "/replay/trajectory" in printed and "/replay/final_frame" in printed
    missing = taxons("replay", store, 1000)
    assert missing.returncode == 2 and "no archived policy 1000" in missing.stderr


def test_goal_frames_of_the_ant_and_the_kuka_follow_the_position():
    from taxons.ant import Ant
    from taxons.kuka import Kuka

    ant = Ant()
    left, right = ant.render_goal((-2.0, 0.0)), ant.render_goal((2.0, 0.0))
    blue = [np.nonzero((f[:, :, 2] > 120) & (f[:, :, 0] < 80))[1].mean() for f in (left, right)]
    assert blue[0] < 20 < 44 < blue[1]
    kuka = Kuka()
    near, far = kuka.render_goal((0.9, 0.2)), kuka.render_goal((0.4, -0.2))
    red = [np.argwhere((f[:, :, 0] > 150) & (f[:, :, 1] < 60)).mean(axis=0) for f in (near, far)]
    assert np.abs(red[0] - red[1]).max() > 5
    kuka.close()
