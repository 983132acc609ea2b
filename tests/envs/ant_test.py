import math

import mujoco
import numpy as np
import pytest

from taxons.envs.ant import ARENA, PARAM_COUNT, SEGMENT, Ant, dmp_controls
from taxons.envs.registry import make_environment


@pytest.fixture(scope="module")
def ant() -> Ant:
    return Ant(steps=120)


def test_model_is_the_standard_ant(ant):
    m = ant.model
    hinges = [j for j in range(m.njnt) if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE]
    assert len(hinges) == 8 and m.nu == 8
    assert np.all(m.actuator_gear[:, 0] == 150)
    assert np.all(m.actuator_ctrlrange == [-1, 1])
    torso = m.geom("torso")
    assert torso.type[0] == mujoco.mjtGeom.mjGEOM_SPHERE and torso.size[0] == 0.25
    legs = [g for g in range(m.ngeom) if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_CAPSULE]
    assert len(legs) == 12 and np.allclose(m.geom_size[legs, 0], 0.08)
    # hip link and thigh 0.2 * sqrt(2) long, shin twice that (half lengths in size[1])
    assert sorted(np.round(m.geom_size[legs, 1] * 2, 3)) == [0.283] * 8 + [0.566] * 4


def test_dmp_controls_follow_amplitude_period_and_phase():
    params = np.zeros((1, PARAM_COUNT))
    params[0, :8] = 0.5  # amplitude
    params[0, 8:16] = -5.0  # period 10 steps
    params[0, 16:] = 2.5  # phase pi / 2
    u = dmp_controls(params, 40)
    assert u.shape == (1, 40, 8)
    assert np.allclose(u[0, :, 0], 0.5 * np.cos(2 * math.pi * np.arange(40) / 10))
    params[0, 8] = 5.0  # period 50 steps
    params[0, :8] = 4.0  # clipped to the control range
    u = dmp_controls(params, 60)
    assert np.allclose(u[0, 0, 0], 1.0) and np.abs(u).max() == 1.0
    assert np.allclose(u[0, 25, 0], -1.0)  # half a period of 50 later


def test_rollout_in_c_equals_python_stepping(ant):
    params = ant.initial_params(np.random.default_rng(0), 3)
    fast, _ = ant.rollout(params)
    slow, _ = Ant(steps=120, rollout=False).rollout(params)
    assert np.array_equal(fast, slow)


def test_an_episode_stops_at_its_end_with_the_states_of_one_uninterrupted_rollout(monkeypatch):
    import mujoco.rollout

    ant = Ant(steps=500)
    params = ant.initial_params(np.random.default_rng(2), 24)
    controls = np.repeat(dmp_controls(params, 500), ant.frame_skip, axis=1)
    n = len(params)
    whole, _ = mujoco.rollout.rollout(
        ant.model,
        ant.data,
        np.tile(ant.initial_state, (n, 1)),
        controls,
        initial_warmstart=np.zeros((n, ant.model.nv)),
    )
    whole = whole[:, ant.frame_skip - 1 :: ant.frame_skip]
    stepped = []
    real = mujoco.rollout.rollout

    def counting(*args, **kwargs):
        states, sensors = real(*args, **kwargs)
        stepped.append(states.shape[1])
        return states, sensors

    monkeypatch.setattr(mujoco.rollout, "rollout", counting)
    final, track = ant.rollout(params, record=True)
    out = np.abs(whole[:, :, 1:3]).max(axis=2) >= ARENA
    end = np.where(out.any(axis=1), out.argmax(axis=1), 499)
    assert np.array_equal(final, whole[np.arange(n), end])
    assert 0 < out.any(axis=1).sum() < n
    # the segments after the one that holds the end are never run
    segments = -(-(end + 1) // SEGMENT)
    assert sum(stepped) == int(np.minimum(segments * SEGMENT, 500).sum()) * ant.frame_skip
    assert sum(stepped) < n * 500 * ant.frame_skip


def test_results_do_not_depend_on_the_batch(ant):
    params = ant.initial_params(np.random.default_rng(1), 6)
    whole = ant.evaluate(params)
    part = ant.evaluate(params[[4, 1]])
    again = make_environment("ant", {"steps": 120}).evaluate(params[[4, 1]])
    for outcome in (part, again):
        assert np.array_equal(outcome.positions, whole.positions[[4, 1]])
        assert np.array_equal(outcome.frames, whole.frames[[4, 1]])


def test_episode_ends_when_the_torso_reaches_the_arena_border():
    ant = Ant(steps=500)
    params = ant.initial_params(np.random.default_rng(2), 64)
    final, track = ant.rollout(params, record=True)
    reached = np.abs(final[:, 1:3]).max(axis=1) >= ARENA
    assert 0 < reached.sum() < len(params)  # some leave, some stay
    for i in np.flatnonzero(reached):
        inside = np.abs(track[i]).max(axis=1) < ARENA
        end = np.argmin(inside)  # the first step on the border
        assert inside[:end].all() and np.all(track[i, end:] == track[i, end])
        assert np.array_equal(track[i, end], final[i, 1:3])
    assert np.all(np.abs(final[~reached, 1:3]) < ARENA)


def test_top_view_shows_the_torso_where_it_is():
    ant = Ant(steps=200)
    params = ant.initial_params(np.random.default_rng(3), 8)
    final, _ = ant.rollout(params)
    outcome = ant.evaluate(params)
    assert outcome.frames.shape == (8, 64, 64, 3) and outcome.frames.dtype == np.uint8
    assert np.array_equal(outcome.frames, ant.render(final))
    half_view = 6.4 * math.tan(math.radians(30))  # camera 6.4 m up, 60 degree view
    for frame, (x, y, z) in zip(outcome.frames, final[:, 1:4], strict=True):
        blue = (frame[:, :, 2] > 120) & (frame[:, :, 0] < 80)
        rows, cols = np.nonzero(blue)
        assert len(rows) >= 4
        scale = 6.4 / (6.4 - z)  # the torso is above the floor: perspective
        # image x follows +x, image rows follow -y
        assert abs(cols.mean() + 0.5 - (scale * x + half_view) / (2 * half_view) * 64) < 1.0
        assert abs(rows.mean() + 0.5 - (half_view - scale * y) / (2 * half_view) * 64) < 1.0


def _ant_pixels(frame: np.ndarray) -> np.ndarray:
    """The blue torso's and the orange legs' pixels of a top view."""
    f = frame.astype(int)
    return ((f[..., 2] > 120) & (f[..., 0] < 80)) | ((f[..., 0] > 150) & (f[..., 2] < 100))


def test_a_raised_camera_shows_the_whole_ant_at_the_border_and_changes_no_episode():
    standard, raised = Ant(steps=200), Ant(steps=200, camera_height=8.0)
    params = standard.initial_params(np.random.default_rng(5), 4)
    states = standard.rollout(params)[0]
    assert np.array_equal(raised.rollout(params)[0], states)  # cameras touch no physics
    assert np.array_equal(Ant(steps=200, camera_height=6.4).render(states), standard.render(states))
    assert not np.array_equal(raised.render(states), standard.render(states))
    at_border = np.array([3.1, 0.0])
    _, cols = np.nonzero(_ant_pixels(standard.render_goal(at_border)))
    assert cols.max() == 63  # the standard view cuts the legs off at the frame's edge
    raised_view = raised.render_goal(at_border)
    _, cols = np.nonzero(_ant_pixels(raised_view))
    assert len(cols) >= 10 and cols.max() < 62  # the whole ant, clear of the edge
    # the floor is drawn out to the edge of the raised view: no background in the corners
    floor = np.array([230, 230, 230])
    assert np.abs(raised_view[[0, 0, -1, -1], [0, -1, 0, -1]].astype(int) - floor).max() < 30


@pytest.mark.parametrize(
    "options, message",
    [
        ({"steps": 0}, "steps"),
        ({"frame_skip": 1.5}, "frame_skip"),
        ({"rollout": 1}, "rollout"),
        ({"integrator": "rk45"}, "integrator"),
        ({"timestep": 0}, "timestep"),
        ({"timestep": 0.1}, "timestep"),
        ({"timestep": True}, "timestep"),
        ({"camera_height": 0.5}, "camera_height"),
        ({"camera_height": "high"}, "camera_height"),
    ],
)
def test_bad_options_are_named(options, message):
    with pytest.raises(ValueError, match=message):
        Ant(**options)


def test_the_timestep_and_integrator_options_reach_the_model():
    ant = Ant(timestep=0.025, frame_skip=2, integrator="implicitfast")
    assert ant.model.opt.timestep == 0.025
    assert ant.model.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    assert Ant().model.opt.timestep == 0.01 and Ant().model.opt.integrator == (
        mujoco.mjtIntegrator.mjINT_RK4
    )
