"""The Lehman & Stanley hard maze with a two-wheeled robot, simulated in batches.

Coordinates are the maze image's: x to the right, y down from the top-left corner, 600x600
world units. Angles are measured from +x towards +y (clockwise on screen), so the start heading
of 45 degrees points down and to the right.

The layout is kept as oriented rectangles (:data:`WALLS`): each wall is a centre line from
(x0, y0) to (x1, y1) with a thickness, fitted once to the 200x200 bitmap of the reference maze
(1 px = 3 units); ``tests/envs/maze_test.py`` checks the rasterised overlap against that bitmap.

The robot (radius 10) senses with three lasers of range 100 at +45, 0 and -45 degrees of its
heading and two front bumpers, and drives with two wheels. Its controller is a fully connected
net 5 -> 5 (sigmoid) -> 2 (tanh) with biases, 42 parameters; the outputs are scaled by 5 and
clipped to +/-4 to give wheel speeds, as in the paper's code. Laser inputs are normalised to
[0, 1] (distance / range, 1 when nothing is in range); bumpers are 0 or 1.

Walls stop the robot: a move whose end position would overlap a wall is cancelled (the
heading still turns), and the bumper on the side of the contact fires for the next step. A move
is at most 4 units, less than the robot's radius, so a robot cannot jump through a wall between
two checks.

The episode's final observation is a 64x64 top view: white floor, black walls, and the robot as
a blue disc. At 64 px the robot's true radius is about one pixel, which the autoencoder learns to
ignore (its loss barely depends on it), so the disc is drawn with radius ``draw_radius`` (40
units by default, about 4 px) and anti-aliased, which lets the picture carry sub-pixel
position.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from taxons.envs.environment import FRAME_SHAPE, EnvironmentSpec, Outcome

__all__ = ["WALLS", "HardMaze", "distance_to_walls", "simulate", "wall_mask"]

WORLD_SIZE = 600.0
ROBOT_RADIUS = 10.0
START = (60.0, 450.0, math.radians(45.0))
LASER_RANGE = 100.0
LASER_ANGLES = (math.radians(45.0), 0.0, math.radians(-45.0))
MAX_WHEEL_SPEED = 4.0
OUTPUT_SCALE = 5.0
N_INPUTS, N_HIDDEN, N_OUTPUTS = 5, 5, 2
PARAM_COUNT = N_HIDDEN * N_INPUTS + N_HIDDEN + N_OUTPUTS * N_HIDDEN + N_OUTPUTS
ROBOT_COLOUR = np.array([0.0, 0.0, 255.0])

#: Walls as (x0, y0, x1, y1, thickness) in world units: the centre line and its full width.
WALLS = np.array(
    [
        (0.0, 4.5, 600.0, 4.5, 9.0),  # outer border: top, bottom, left, right
        (0.0, 595.5, 600.0, 595.5, 9.0),
        (4.5, 0.0, 4.5, 600.0, 9.0),
        (595.5, 0.0, 595.5, 600.0, 9.0),
        (3.0, 134.0, 172.5, 147.5, 18.5),  # upper wall, left part
        (397.5, 79.0, 171.0, 147.0, 15.5),  # upper wall, rising right part
        (175.5, 144.0, 175.5, 457.5, 14.5),  # long vertical wall
        (4.5, 215.0, 107.5, 348.5, 16.0),  # short diagonal at the left
        (177.0, 306.5, 462.5, 466.0, 14.0),  # middle diagonal
        (259.0, 258.0, 597.5, 434.5, 13.5),  # right diagonal
        (324.0, 472.5, 217.0, 597.5, 14.5),  # bottom diagonal
    ],
    dtype=np.float64,
)


def _wall_boxes(walls: np.ndarray) -> np.ndarray:
    """Precomputes each wall as (cx, cy, ux, uy, half_length, half_thickness, xmin, xmax,
    ymin, ymax): centre, unit direction, half extents and axis-aligned bounds."""
    x0, y0, x1, y1, th = walls.T
    length = np.hypot(x1 - x0, y1 - y0)
    ux, uy = (x1 - x0) / length, (y1 - y0) / length
    hl, ht = length / 2, th / 2
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    ex = np.abs(ux) * hl + np.abs(uy) * ht
    ey = np.abs(uy) * hl + np.abs(ux) * ht
    return np.stack([cx, cy, ux, uy, hl, ht, cx - ex, cx + ex, cy - ey, cy + ey], 1)


BOXES = _wall_boxes(WALLS)


def wall_mask(size: int, supersample: int = 1) -> np.ndarray:
    """Rasterises :data:`WALLS` to a (size, size) float array of wall coverage in [0, 1].

    Each pixel is sampled at ``supersample`` x ``supersample`` points; with 1 it is sampled at
    its centre, which is how the reference bitmap is compared.
    """
    step = WORLD_SIZE / size
    offsets = (np.arange(supersample) + 0.5) / supersample
    coords = (np.arange(size)[:, None] + offsets[None, :]).ravel() * step
    ys, xs = np.meshgrid(coords, coords, indexing="ij")
    inside = np.zeros(xs.shape, dtype=bool)
    for cx, cy, ux, uy, hl, ht, *_ in BOXES:
        t = (xs - cx) * ux + (ys - cy) * uy
        o = -(xs - cx) * uy + (ys - cy) * ux
        inside |= (np.abs(t) <= hl) & (np.abs(o) <= ht)
    return inside.reshape(size, supersample, size, supersample).mean(axis=(1, 3))


def distance_to_walls(points: np.ndarray) -> np.ndarray:
    """Distance from each (x, y) of ``points`` (N, 2) to the nearest wall (0 inside one)."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    best = np.full(len(points), np.inf)
    for cx, cy, ux, uy, hl, ht, *_ in BOXES:
        dx, dy = points[:, 0] - cx, points[:, 1] - cy
        t = np.maximum(np.abs(dx * ux + dy * uy) - hl, 0)
        o = np.maximum(np.abs(-dx * uy + dy * ux) - ht, 0)
        best = np.minimum(best, np.hypot(t, o))
    return best


@numba.njit(cache=True, inline="always")
def _overlaps(boxes, x, y, radius):
    """Index of the first wall the disc overlaps, or -1."""
    for w in range(boxes.shape[0]):
        if x < boxes[w, 6] - radius or x > boxes[w, 7] + radius:
            continue
        if y < boxes[w, 8] - radius or y > boxes[w, 9] + radius:
            continue
        dx, dy = x - boxes[w, 0], y - boxes[w, 1]
        t = abs(dx * boxes[w, 2] + dy * boxes[w, 3]) - boxes[w, 4]
        o = abs(-dx * boxes[w, 3] + dy * boxes[w, 2]) - boxes[w, 5]
        t = max(t, 0.0)
        o = max(o, 0.0)
        if t * t + o * o < radius * radius:
            return w
    return -1


@numba.njit(cache=True)
def _laser(boxes, x, y, angle, reach):
    """Distance along the ray from (x, y) at ``angle`` to the nearest wall, at most ``reach``."""
    dx, dy = math.cos(angle), math.sin(angle)
    best = reach
    for w in range(boxes.shape[0]):
        if x < boxes[w, 6] - reach or x > boxes[w, 7] + reach:
            continue
        if y < boxes[w, 8] - reach or y > boxes[w, 9] + reach:
            continue
        ux, uy = boxes[w, 2], boxes[w, 3]
        px, py = x - boxes[w, 0], y - boxes[w, 1]
        # slab test in the wall's frame: along its length (t) and across it (o)
        t0, td = px * ux + py * uy, dx * ux + dy * uy
        o0, od = -px * uy + py * ux, -dx * uy + dy * ux
        lo, hi = 0.0, best
        ok = True
        for origin, direction, half in ((t0, td, boxes[w, 4]), (o0, od, boxes[w, 5])):
            if abs(direction) < 1e-12:
                if abs(origin) > half:
                    ok = False
                    break
            else:
                a = (-half - origin) / direction
                b = (half - origin) / direction
                if a > b:
                    a, b = b, a
                lo = max(lo, a)
                hi = min(hi, b)
                if lo > hi:
                    ok = False
                    break
        if ok and lo < best:
            best = lo
    return best


@numba.njit(cache=True)
def _sigmoid(v):
    return 1.0 / (1.0 + math.exp(-v))


@numba.njit(cache=True)
def simulate(params, starts, boxes, steps, trajectory):
    """Runs one episode per row of ``params`` (float (B, 42)) from the poses ``starts``
    ((B, 3): x, y, heading); returns the final (x, y, heading) (B, 3).

    ``trajectory`` is a (B, T, 2) float64 array that receives the positions of every step when
    T == ``steps``; pass a (B, 0, 2) array to skip recording.
    """
    n = params.shape[0]
    out = np.empty((n, 3))
    inputs = np.empty(N_INPUTS)
    hidden = np.empty(N_HIDDEN)
    wheels = np.empty(N_OUTPUTS)
    record = trajectory.shape[1] == steps
    for r in range(n):
        p = params[r].astype(np.float64)
        w1 = p[0 : N_HIDDEN * N_INPUTS].reshape(N_HIDDEN, N_INPUTS)
        b1 = p[N_HIDDEN * N_INPUTS : N_HIDDEN * N_INPUTS + N_HIDDEN]
        k = N_HIDDEN * N_INPUTS + N_HIDDEN
        w2 = p[k : k + N_OUTPUTS * N_HIDDEN].reshape(N_OUTPUTS, N_HIDDEN)
        b2 = p[k + N_OUTPUTS * N_HIDDEN :]
        x, y, heading = starts[r, 0], starts[r, 1], starts[r, 2]
        bump_plus, bump_minus = 0.0, 0.0
        for s in range(steps):
            for i in range(3):
                inputs[i] = (
                    _laser(boxes, x, y, heading + LASER_ANGLES[i], LASER_RANGE) / LASER_RANGE
                )
            inputs[3] = bump_plus
            inputs[4] = bump_minus
            for h in range(N_HIDDEN):
                acc = b1[h]
                for i in range(N_INPUTS):
                    acc += w1[h, i] * inputs[i]
                hidden[h] = _sigmoid(acc)
            for o in range(N_OUTPUTS):
                acc = b2[o]
                for h in range(N_HIDDEN):
                    acc += w2[o, h] * hidden[h]
                wheels[o] = min(
                    max(OUTPUT_SCALE * math.tanh(acc), -MAX_WHEEL_SPEED), MAX_WHEEL_SPEED
                )
            left, right = wheels[0], wheels[1]
            # differential drive, wheels 2 * radius apart
            heading += (right - left) / (2.0 * ROBOT_RADIUS)
            heading = math.atan2(math.sin(heading), math.cos(heading))
            speed = 0.5 * (left + right)
            nx, ny = x + speed * math.cos(heading), y + speed * math.sin(heading)
            hit = _overlaps(boxes, nx, ny, ROBOT_RADIUS)
            bump_plus, bump_minus = 0.0, 0.0
            if hit < 0:
                x, y = nx, ny
            else:
                # bearing of the contact: the wall point nearest to the attempted position
                dx, dy = nx - boxes[hit, 0], ny - boxes[hit, 1]
                ux, uy = boxes[hit, 2], boxes[hit, 3]
                t = min(max(dx * ux + dy * uy, -boxes[hit, 4]), boxes[hit, 4])
                o = min(max(-dx * uy + dy * ux, -boxes[hit, 5]), boxes[hit, 5])
                cxp = boxes[hit, 0] + t * ux - o * uy
                cyp = boxes[hit, 1] + t * uy + o * ux
                bearing = math.atan2(cyp - ny, cxp - nx) - heading
                bearing = math.atan2(math.sin(bearing), math.cos(bearing))
                if 0.0 <= bearing <= 0.5 * math.pi:
                    bump_plus = 1.0
                elif -0.5 * math.pi <= bearing < 0.0:
                    bump_minus = 1.0
            if record:
                trajectory[r, s, 0] = x
                trajectory[r, s, 1] = y
        out[r, 0], out[r, 1], out[r, 2] = x, y, heading
    return out


@numba.njit(cache=True)
def _draw_robots(background, positions, radius, colour, supersample):
    """Draws each robot on a copy of ``background`` (H, W, 3 float) as an anti-aliased disc."""
    n = positions.shape[0]
    size = background.shape[0]
    scale = size / WORLD_SIZE
    frames = np.empty((n, size, size, 3), dtype=np.uint8)
    for r in range(n):
        img = background.copy()
        cx, cy, rad = positions[r, 0] * scale, positions[r, 1] * scale, radius * scale
        i0, i1 = max(int(cy - rad) - 1, 0), min(int(cy + rad) + 2, size)
        j0, j1 = max(int(cx - rad) - 1, 0), min(int(cx + rad) + 2, size)
        for i in range(i0, i1):
            for j in range(j0, j1):
                hits = 0
                for a in range(supersample):
                    for b in range(supersample):
                        py = i + (a + 0.5) / supersample
                        px = j + (b + 0.5) / supersample
                        if (px - cx) ** 2 + (py - cy) ** 2 <= rad * rad:
                            hits += 1
                alpha = hits / (supersample * supersample)
                for c in range(3):
                    img[i, j, c] = img[i, j, c] * (1.0 - alpha) + colour[c] * alpha
        for i in range(size):
            for j in range(size):
                for c in range(3):
                    frames[r, i, j, c] = np.uint8(min(max(round(img[i, j, c]), 0.0), 255.0))
    return frames


class HardMaze:
    """The hard maze environment (registered as ``"maze"``).

    Args:
        steps: episode length in simulation steps (the paper: 2000).
        draw_radius: radius, in world units, of the robot's disc in the final frame.
        init_std: standard deviation of the normal prior of the initial policy parameters.
    """

    #: positions are in the maze image's coordinates: world units, y down
    position_units = "world units"
    y_down = True
    #: the robot's start, bottom left
    start_position = START[:2]

    @staticmethod
    def obstacle_map(size: int) -> np.ndarray:
        """The walls over the 600-unit square, (size, size) coverage sampled at pixel centres."""
        return wall_mask(size)

    @staticmethod
    def reachable(points: np.ndarray) -> np.ndarray:
        """The points where the robot's centre can be: farther than its radius from a wall."""
        return distance_to_walls(points) > ROBOT_RADIUS

    def __init__(self, *, steps: int = 2000, draw_radius: float = 40.0, init_std: float = 1.0):
        if not isinstance(steps, int) or steps < 1:
            raise ValueError(f"environment.steps must be a positive integer, got {steps!r}")
        if not draw_radius > 0:
            raise ValueError(f"environment.draw_radius must be positive, got {draw_radius!r}")
        if not init_std > 0:
            raise ValueError(f"environment.init_std must be positive, got {init_std!r}")
        self.steps = steps
        self.draw_radius = float(draw_radius)
        self.init_std = float(init_std)
        self.spec = EnvironmentSpec(
            name="maze",
            param_count=PARAM_COUNT,
            bounds=np.array([[0.0, WORLD_SIZE], [0.0, WORLD_SIZE]]),
            param_limit=5.0,
        )
        self._background: np.ndarray | None = None

    @property
    def background(self) -> np.ndarray:
        """The empty maze as a float (64, 64, 3) image in [0, 255]."""
        if self._background is None:
            walls = wall_mask(FRAME_SHAPE[0], supersample=4)
            self._background = np.repeat((255.0 * (1.0 - walls))[:, :, None], 3, axis=2)
        return self._background

    def initial_params(self, rng: np.random.Generator, n: int) -> np.ndarray:
        limit = self.spec.param_limit
        draws = rng.normal(0.0, self.init_std, size=(n, PARAM_COUNT))
        return np.clip(draws, -limit, limit).astype(np.float32)

    def rollout(
        self, params: np.ndarray, *, record: bool = False, starts: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Final (x, y, heading) (B, 3) and, with ``record``, every step's (x, y) (B, T, 2).

        ``starts`` ((B, 3) x, y, heading) replaces the maze's start pose, for tests and tools.
        """
        params = np.ascontiguousarray(params, dtype=np.float32)
        if params.ndim != 2 or params.shape[1] != PARAM_COUNT:
            raise ValueError(f"maze policies have {PARAM_COUNT} parameters, got {params.shape}")
        if starts is None:
            starts = np.tile(np.array(START), (len(params), 1))
        starts = np.ascontiguousarray(starts, dtype=np.float64)
        trajectory = np.zeros((params.shape[0], self.steps if record else 0, 2))
        final = simulate(params, starts, BOXES, self.steps, trajectory)
        return final, trajectory

    def render(self, positions: np.ndarray) -> np.ndarray:
        """The 64x64 top view with a robot at each (x, y) of ``positions`` (B, 2)."""
        positions = np.ascontiguousarray(positions, dtype=np.float64)
        return _draw_robots(self.background, positions, self.draw_radius, ROBOT_COLOUR, 4)

    def render_goal(self, position: np.ndarray) -> np.ndarray:
        """The final frame of an episode ending at ``position`` (x, y), for goal reaching."""
        return self.render(np.asarray(position, dtype=np.float64).reshape(1, 2))[0]

    def evaluate(self, params: np.ndarray) -> Outcome:
        final, _ = self.rollout(params)
        positions = final[:, :2]
        return Outcome(frames=self.render(positions), positions=positions.astype(np.float32))
