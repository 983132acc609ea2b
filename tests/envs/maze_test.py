import math

import numpy as np
import pytest

from taxons.envs import maze
from taxons.envs.maze import (
    BOXES,
    PARAM_COUNT,
    ROBOT_RADIUS,
    START,
    WALLS,
    HardMaze,
    distance_to_walls,
    wall_mask,
)


def constant_wheels(left: float, right: float, n: int = 1) -> np.ndarray:
    """Policies whose outputs ignore the sensors: zero weights, output biases set so that
    clip(5 * tanh(b), -4, 4) gives the wheel speeds."""
    params = np.zeros((n, PARAM_COUNT), np.float32)
    params[:, -2] = math.atanh(left / maze.OUTPUT_SCALE)
    params[:, -1] = math.atanh(right / maze.OUTPUT_SCALE)
    return params


def test_layout_matches_reference_bitmap(maze_bitmap):
    ours = wall_mask(200) > 0.5
    iou = (ours & maze_bitmap).sum() / (ours | maze_bitmap).sum()
    assert iou >= 0.98, iou


def test_start_is_free_in_image_frame(maze_bitmap):
    x, y, _ = START
    assert not maze_bitmap[int(y / 3), int(x / 3)]
    assert distance_to_walls(np.array([[x, y]]))[0] > ROBOT_RADIUS
    # the same point in a y-up frame would be inside the upper wall region's reach
    assert maze_bitmap[int((600 - 450) / 3) - 4 : int((600 - 450) / 3) + 4, :].any()


def test_walls_never_crossed_from_many_poses():
    rng = np.random.default_rng(1)
    starts = []
    while len(starts) < 300:
        x, y = rng.uniform(10, 590, size=2)
        if distance_to_walls(np.array([[x, y]]))[0] > ROBOT_RADIUS + 1:
            starts.append((x, y, rng.uniform(-math.pi, math.pi)))
    starts = np.array(starts)
    n = len(starts)
    # straight at full speed into whatever is ahead, and some curving and reversing robots
    speeds = np.array([(4.0, 4.0), (4.0, 3.5), (-4.0, -4.0), (3.9, 4.0)])
    params = np.concatenate([constant_wheels(left, right, n) for left, right in speeds])
    starts = np.tile(starts, (len(speeds), 1))
    env = HardMaze(steps=400)
    final, trajectory = env.rollout(params, record=True, starts=starts)
    points = trajectory.reshape(-1, 2)
    assert distance_to_walls(points).min() >= ROBOT_RADIUS - 1e-9
    # consecutive positions are at most one step apart, so no step can pass through a wall
    steps = np.linalg.norm(np.diff(trajectory, axis=1), axis=2)
    assert steps.max() <= 4.0 + 1e-9
    assert 2 * (ROBOT_RADIUS + WALLS[:, 4].min() / 2) > 4.0
    # straight robots end against a wall: they were stopped, not merely slowed
    straight = distance_to_walls(final[:n, :2])
    assert np.all(straight < ROBOT_RADIUS + 4.0 + 1e-9)
    assert np.all((final[:, 0] > 0) & (final[:, 0] < 600) & (final[:, 1] > 0) & (final[:, 1] < 600))


def test_laser_distances():
    # bottom wall's inner face is at y = 591; facing down (+y) from y = 540 it is 51 away
    assert maze._laser(BOXES, 60.0, 540.0, math.pi / 2, 100.0) == pytest.approx(51.0)
    # nothing within range straight up from the start of a clear corridor
    assert maze._laser(BOXES, 60.0, 450.0, math.pi / 2, 100.0) == pytest.approx(100.0)
    # left wall's inner face is at x = 9
    assert maze._laser(BOXES, 40.0, 500.0, math.pi, 100.0) == pytest.approx(31.0)


def test_robot_turns_and_moves_as_a_differential_drive():
    env = HardMaze(steps=10)
    final, traj = env.rollout(constant_wheels(2.0, 2.0), record=True)
    x0, y0, h0 = START
    assert final[0, 0] == pytest.approx(x0 + 20 * math.cos(h0))
    assert final[0, 1] == pytest.approx(y0 + 20 * math.sin(h0))
    final, _ = env.rollout(constant_wheels(-1.0, 1.0))
    assert final[0, :2] == pytest.approx([x0, y0])
    assert final[0, 2] == pytest.approx(h0 + 10 * 2.0 / (2 * ROBOT_RADIUS))


def test_bumpers_fire_against_a_wall():
    # a controller that reverses when a bumper fires: full speed ahead, the bumper inputs
    # drive a hidden unit that pulls both wheels back
    params = constant_wheels(4.0, 4.0)[0]
    w1 = np.zeros((5, 5))
    w1[0, 3] = w1[0, 4] = 20.0
    b1 = np.full(5, -10.0)
    w2 = np.zeros((2, 5))
    w2[:, 0] = -20.0
    params[:25], params[25:30], params[30:40] = w1.ravel(), b1, w2.ravel()
    starts = np.array([[60.0, 560.0, math.pi / 2]])  # facing the bottom wall, 20 units away
    env = HardMaze(steps=40)
    _, traj = env.rollout(params[None], record=True, starts=starts)
    # it reaches the wall, and the bumper makes it back off (the same robot without the
    # bumper wiring presses on and never moves back)
    assert traj[0, :, 1].max() == pytest.approx(591 - ROBOT_RADIUS, abs=4.0)
    assert np.diff(traj[0, :, 1]).min() < -3.0
    _, blind = env.rollout(constant_wheels(4.0, 4.0), record=True, starts=starts)
    assert np.diff(blind[0, :, 1]).min() >= 0.0


def test_evaluation_is_independent_of_the_batch():
    env = HardMaze(steps=300)
    params = env.initial_params(np.random.default_rng(0), 12)
    whole = env.evaluate(params)
    parts = [env.evaluate(params[i : i + 1]) for i in range(len(params))]
    assert np.array_equal(whole.positions, np.concatenate([p.positions for p in parts]))
    assert np.array_equal(whole.frames, np.concatenate([p.frames for p in parts]))


def test_frame_shows_maze_and_robot():
    env = HardMaze()
    frames = env.render(np.array([[60.0, 450.0], [500.0, 100.0]]))
    assert frames.shape == (2, 64, 64, 3) and frames.dtype == np.uint8
    for frame, (x, y) in zip(frames, [(60, 450), (500, 100)], strict=True):
        i, j = int(y * 64 / 600), int(x * 64 / 600)
        assert tuple(frame[i, j]) == (0, 0, 255)
    background = env.render(np.array([[-1000.0, -1000.0]]))[0]
    assert (background[0, 0] == 0).all() and (background[40, 10] == 255).all()
    assert not (background[..., 2] > background[..., 0]).any()


def test_options_are_validated():
    with pytest.raises(ValueError, match="steps"):
        HardMaze(steps=0)
    with pytest.raises(TypeError):
        HardMaze(stepz=10)
