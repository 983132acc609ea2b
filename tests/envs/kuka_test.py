import numpy as np
import pybullet
import pytest

import taxons.envs.kuka as kuka_module
from taxons.envs.kuka import (
    CUBE_START,
    MOVE_FRACTION,
    READY_POSE,
    TABLE_REGION,
    Kuka,
    joint_targets,
)


@pytest.fixture(scope="module")
def kuka() -> Kuka:
    env = Kuka(steps=100)
    yield env
    env.close()


def test_scene_is_the_arm_the_table_and_the_cube(kuka):
    kuka._connect()
    c = kuka._client
    assert pybullet.getNumBodies(physicsClientId=c) == 3
    joints = [pybullet.getJointInfo(kuka._arm, j, physicsClientId=c) for j in range(7)]
    assert all(info[2] == pybullet.JOINT_REVOLUTE for info in joints)
    assert np.allclose(kuka.limits, [2.967, 2.094, 2.967, 2.094, 2.967, 2.094, 3.054], atol=1e-3)
    # the cube rests on the table top: it stays where it was put
    kuka._reset()
    for _ in range(2400):
        pybullet.stepSimulation(physicsClientId=c)
    pos, _ = pybullet.getBasePositionAndOrientation(kuka._cube, physicsClientId=c)
    assert np.allclose(pos[:2], CUBE_START[:2], atol=1e-3) and abs(pos[2] - 0.045) < 1e-3


def test_trajectory_starts_upright_and_passes_each_waypoint():
    limits = np.full(7, 3.0)
    params = np.random.default_rng(0).uniform(-5, 5, (2, 21))
    targets = joint_targets(params, limits, 100, spread=0.8)
    assert targets.shape == (2, 100, 7)
    assert np.all(targets[:, 0] == 0.0)
    poses = READY_POSE + params.reshape(2, 3, 7) / 5 * 0.8
    for k in range(3):
        t = round((k + 1) / 3 * MOVE_FRACTION * 100)
        assert np.allclose(targets[:, t], poses[:, k], atol=0.02)
    assert np.allclose(targets[:, 80:], poses[:, 2][:, None], atol=1e-12)  # held to the end
    # within the joint limits whatever the genes
    wild = joint_targets(np.full((1, 21), 5.0), np.full(7, 1.0), 50, spread=3.0)
    assert np.abs(wild).max() <= 1.0


def test_results_are_exact_and_independent_of_the_batch(kuka):
    params = kuka.initial_params(np.random.default_rng(1), 6)
    whole = kuka.evaluate(params)
    part = kuka.evaluate(params[[5, 2]])
    fresh = Kuka(steps=100)
    again = fresh.evaluate(params[[5, 2]])
    fresh.close()
    for outcome in (part, again):
        assert np.array_equal(outcome.positions, whole.positions[[5, 2]])
        assert np.array_equal(outcome.frames, whole.frames[[5, 2]])


def test_final_frame_shows_the_cube_not_the_arm(kuka):
    params = kuka.initial_params(np.random.default_rng(4), 16)
    outcome = kuka.evaluate(params)
    c = kuka._client
    assert all(pybullet.getJointState(kuka._arm, j, physicsClientId=c)[0] == 0.0 for j in range(7))
    kuka._reset()
    initial = kuka._frame()
    shift = np.linalg.norm(outcome.positions - np.array(CUBE_START[:2]), axis=1)
    still, moved = shift < 1e-3, shift > 0.01
    assert still.any() and moved.any()
    # a policy that left the cube in place leaves the starting picture, arm and all
    for frame in outcome.frames[still]:
        assert np.abs(frame.astype(int) - initial).max() <= 8
    for frame in outcome.frames[moved]:
        assert np.abs(frame.astype(int) - initial).max() > 30
    red = (initial[:, :, 0] > 150) & (initial[:, :, 1] < 60)
    assert red.sum() >= 4  # the cube is in view


def test_episode_ends_when_the_cube_leaves_the_table(monkeypatch):
    # the table reaches x = 1.25, past the region's 1.1: a cube put there is off at once
    monkeypatch.setattr(kuka_module, "CUBE_START", (1.2, 0.0, 0.05))
    env = Kuka(steps=50)
    final, track = env.rollout(np.zeros((1, 21), np.float32), record=True)
    env.close()
    assert final[0, 0] > TABLE_REGION[0, 1]
    assert np.all(track[0] == final[0])


def test_without_the_border_stop_every_episode_runs_all_its_steps(monkeypatch):
    params = Kuka().initial_params(np.random.default_rng(3), 12)
    env = Kuka(steps=60)
    final, track = env.rollout(params, record=True)
    env.close()
    (lo_x, hi_x), (lo_y, hi_y) = TABLE_REGION
    x, y = track[..., 0], track[..., 1]
    inside = ((lo_x <= x) & (x <= hi_x) & (lo_y <= y) & (y <= hi_y)).all(axis=1)
    moved = np.abs(track[:, -1] - track[:, 0]).max(axis=1) > 0.01
    assert (inside & moved).any() and not inside.all()
    free = Kuka(steps=60, stop_at_border=False)
    f_final, f_track = free.rollout(params, record=True)
    # where the cube stayed on the table nothing changes; where it left, the stop froze its
    # track at the step it left, and without the stop it goes on moving from there
    assert np.array_equal(f_track[inside], track[inside])
    for b in np.flatnonzero(~inside):
        left = np.argmax(~((lo_x <= x[b]) & (x[b] <= hi_x) & (lo_y <= y[b]) & (y[b] <= hi_y)))
        assert np.array_equal(f_track[b, : left + 1], track[b, : left + 1])
        assert np.all(track[b, left:] == final[b])
        assert np.any(f_track[b, left + 1 :] != final[b])
    # a region the untouched cube is already outside: with the stop each episode ends at its
    # first step; without it, the region changes nothing
    monkeypatch.setattr(kuka_module, "TABLE_REGION", np.array([[0.1, 0.6], [-0.45, 0.45]]))
    stopped = Kuka(steps=60)
    s_final, s_track = stopped.rollout(params, record=True)
    stopped.close()
    assert np.all(s_track == s_track[:, :1])
    assert np.all(np.abs(s_final - np.array(CUBE_START[:2])) < 0.01)
    assert np.array_equal(free.rollout(params, record=True)[1], f_track)
    free.close()


@pytest.mark.parametrize(
    "options, message",
    [
        ({"steps": 0}, "steps"),
        ({"waypoints": 2.0}, "waypoints"),
        ({"spread": -1}, "spread"),
        ({"stop_at_border": "no"}, "stop_at_border"),
        ({"stop_at_border": 0}, "stop_at_border"),
    ],
)
def test_bad_options_are_named(options, message):
    with pytest.raises(ValueError, match=message):
        Kuka(**options)
