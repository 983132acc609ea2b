"""A 7-joint KUKA iiwa arm pushing a red cube on a table, in pybullet.

The scene follows the paper author's later Kuka code: pybullet_data's ``kuka_iiwa/model.urdf``
with its base at (-0.1, 0, 0.07), ``table/table.urdf`` at (0.5, 0, -0.63) (its top at z = 0),
and a red 0.1 m cube of 0.1 kg with lateral friction 1 put at (0.7, 0, 0.05) and let settle
for one simulated second before the episode's start state is saved; gravity
-10 m/s^2, 150 solver iterations, pybullet's 1/240 s step, in ``DIRECT`` mode.

Controller: joint-position control (pybullet's ``POSITION_CONTROL``, the URDF's 300 N m
effort limit) along a trajectory through ``waypoints`` (3) poses. Each pose has one gene per
joint in [-5, 5], read as an offset ``g / 5 * spread`` (``spread`` 0.8 rad) from a ready pose of
(0, 90, 0, -50, 0, 90, 0) degrees, clipped to the joint's limits; the 21 parameters are pose-major
(``params[7 k + j]`` is joint j of waypoint k). The ready pose bends the arm over the table with
its flange at the cube's height, 0.2 m short of it: with genes spread over the whole joint range
instead, only 1 to 3% of random policies touch the cube at all, against about 25% here
(``python -m experiments.kuka_reach``). The targets start at the arm's initial pose (upright, all
angles 0), move to each waypoint in turn along a cosine ease over equal stretches of the first 80%
of the episode, and hold the last pose for the remaining 20%, which lets the cube come to rest.
Targets change every ``frame_skip`` (5) physics steps: one control step.

Episode: ``steps`` (400) control steps, 2000 physics steps, or until the cube leaves the table
region x in [0.1, 1.1], |y| <= 0.45 (that code's bounds, which are also the coverage bounds).
That early end comes from the author's later code; the paper's text ends only the ant's episode
at a border, so ``stop_at_border=False`` runs every episode for all its steps, the kuka as the
paper writes it. There is no floor: a cube pushed off the table falls out of view, and coverage
counts its (x, y) in the grid's outer ring, as it counts every outcome past the bounds. At the
episode's end the arm is put back in its initial pose, without stepping the physics, so the final
frame shows where the cube ended and not the arm. The frame is a 64x64 RGB elevated side view of the
table (``ER_TINY_RENDERER``); the ground truth is the cube's final (x, y).

Every episode starts from a rebuilt start: the cube is removed and created anew at its start,
the arm is put upright at rest with its motors aimed there, and the cube is let settle again.
pybullet's ``restoreState`` is not enough for that: it restores positions and velocities but not
the contact manifolds and the solver's warm-start impulses, so an episode's result differed (by
up to 3e-6 m) with the episodes that ran before it in the same worker, and resumes, worker counts
and replaced workers were not bit-identical. Removing the cube drops every contact it had. The
rebuilt start costs about 8 ms, 4 % of an episode, where a whole ``resetSimulation`` and reload
would cost 41 ms, 22 % (``python -m benchmarks.kuka_split``).
"""

from __future__ import annotations

import contextlib

import numpy as np

from taxons.envs.environment import FRAME_SHAPE, EnvironmentSpec, Outcome
from taxons.util.fds import quiet_output

__all__ = ["Kuka", "joint_targets"]

N_JOINTS = 7
GENE_LIMIT = 5.0
ARM_BASE = (-0.1, 0.0, 0.07)
TABLE_BASE = (0.5, 0.0, -0.63)
CUBE_START = (0.7, 0.0, 0.05)
CUBE_HALF = 0.05
CUBE_MASS = 0.1
TABLE_REGION = np.array([[0.1, 1.1], [-0.45, 0.45]])
MOVE_FRACTION = 0.8
SETTLE_STEPS = 240
READY_POSE = np.radians([0.0, 90.0, 0.0, -50.0, 0.0, 90.0, 0.0])
CAMERA = {"target": (0.6, 0.0, 0.0), "distance": 1.2, "yaw": 90.0, "pitch": -45.0}


with quiet_output():
    import pybullet
    import pybullet_data


def joint_targets(
    params: np.ndarray, limits: np.ndarray, steps: int, spread: float = 0.8
) -> np.ndarray:
    """Joint-position targets (B, steps, 7) of each policy in ``params`` (B, 7 K).

    Args:
        params: genes, pose-major: ``params[:, 7 k + j]`` is joint j of waypoint k.
        limits: (7,) joint limits in radians.
        steps: control steps of the episode.
        spread: a gene g means the angle ``READY_POSE + g / 5 * spread``, within the limits.
    """
    params = np.asarray(params, dtype=np.float64)
    n, k = len(params), params.shape[1] // N_JOINTS
    poses = READY_POSE + params.reshape(n, k, N_JOINTS) / GENE_LIMIT * spread
    poses = np.clip(poses, -limits, limits)
    poses = np.concatenate([np.zeros((n, 1, N_JOINTS)), poses], axis=1)  # start upright
    # progress along the waypoints: 0 at the start, k at MOVE_FRACTION of the episode and after
    s = np.minimum(np.arange(steps) / (MOVE_FRACTION * steps), 1.0) * k
    seg = np.minimum(s.astype(np.int64), k - 1)
    ease = (1.0 - np.cos(np.pi * (s - seg))) / 2.0
    start, end = poses[:, seg], poses[:, seg + 1]
    return start + (end - start) * ease[None, :, None]


class Kuka:
    """The kuka environment (registered as ``"kuka"``).

    Args:
        steps: episode length in control steps.
        frame_skip: physics steps (1/240 s) per control step.
        waypoints: poses of the trajectory; the policy has ``7 * waypoints`` parameters.
        spread: radians a gene of 5 moves a joint away from the ready pose.
        stop_at_border: end the episode when the cube leaves the table region (the author's
            later code); False runs all ``steps`` (the paper's text).
    """

    #: positions in metres, y up (as the top camera shows them)
    position_units = "m"
    #: where the cube starts on the table
    start_position = CUBE_START[:2]
    #: how plots draw the arena: the table top, which covers the bounds (the region at whose
    #: edge an episode ends)
    floor_colour = (222, 205, 170)

    def __init__(
        self,
        *,
        steps: int = 400,
        frame_skip: int = 5,
        waypoints: int = 3,
        spread: float = 0.8,
        stop_at_border: bool = True,
    ):
        for key, value in (("steps", steps), ("frame_skip", frame_skip), ("waypoints", waypoints)):
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ValueError(f"environment.{key} must be a positive integer, got {value!r}")
        if isinstance(spread, bool) or not isinstance(spread, (int, float)) or not spread > 0:
            raise ValueError(f"environment.spread must be a positive number, got {spread!r}")
        if not isinstance(stop_at_border, bool):
            raise ValueError(
                f"environment.stop_at_border must be true or false, got {stop_at_border!r}"
            )
        self.steps = steps
        self.stop_at_border = stop_at_border
        self.frame_skip = frame_skip
        self.waypoints = waypoints
        self.spread = float(spread)
        self.spec = EnvironmentSpec(
            name="kuka",
            param_count=N_JOINTS * waypoints,
            bounds=TABLE_REGION.copy(),
            param_limit=GENE_LIMIT,
        )
        self._client: int | None = None

    # the simulator is built on first use, so that building the object in the main process
    # (for its spec) costs nothing and workers each get their own
    def _connect(self) -> int:
        if self._client is not None:
            return self._client
        p = pybullet
        with quiet_output():
            client = p.connect(p.DIRECT)
            p.setAdditionalSearchPath(pybullet_data.getDataPath(), physicsClientId=client)
            p.setGravity(0, 0, -10, physicsClientId=client)
            p.setPhysicsEngineParameter(numSolverIterations=150, physicsClientId=client)
            self._arm = p.loadURDF(
                "kuka_iiwa/model.urdf", ARM_BASE, useFixedBase=True, physicsClientId=client
            )
            p.loadURDF("table/table.urdf", TABLE_BASE, useFixedBase=True, physicsClientId=client)
        half = [CUBE_HALF] * 3
        self._cube_shapes = (
            p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=client),
            p.createVisualShape(
                p.GEOM_BOX, halfExtents=half, rgbaColor=[1, 0, 0, 1], physicsClientId=client
            ),
        )
        # deterministic pair order: the broadphase otherwise orders pairs by the history of
        # body ids, which the cube's re-creation changes
        p.setPhysicsEngineParameter(deterministicOverlappingPairs=1, physicsClientId=client)
        self._cube = None
        self._joints = list(range(N_JOINTS))
        self.limits = np.array(
            [p.getJointInfo(self._arm, j, physicsClientId=client)[9] for j in self._joints]
        )
        self._forces = [
            p.getJointInfo(self._arm, j, physicsClientId=client)[10] for j in self._joints
        ]
        self._client = client
        self._reset()
        self._view = p.computeViewMatrixFromYawPitchRoll(
            cameraTargetPosition=CAMERA["target"],
            distance=CAMERA["distance"],
            yaw=CAMERA["yaw"],
            pitch=CAMERA["pitch"],
            roll=0.0,
            upAxisIndex=2,
        )
        self._projection = p.computeProjectionMatrixFOV(fov=60.0, aspect=1.0, nearVal=0.1, farVal=5)
        return client

    def _reset(self) -> None:
        """Puts the scene in its start state, with nothing carried over from earlier episodes:
        a new cube at its start, the arm upright and at rest, then the cube let settle on the
        table (it sinks 5 mm into its contact), so an untouched cube ends where it began."""
        p, c = pybullet, self._client
        if self._cube is not None:
            p.removeBody(self._cube, physicsClientId=c)
        for j in self._joints:
            p.resetJointState(self._arm, j, 0.0, 0.0, physicsClientId=c)
        p.setJointMotorControlArray(
            self._arm,
            self._joints,
            p.POSITION_CONTROL,
            targetPositions=[0.0] * N_JOINTS,
            forces=self._forces,
            physicsClientId=c,
        )
        collision, visual = self._cube_shapes
        self._cube = p.createMultiBody(
            baseMass=CUBE_MASS,
            baseCollisionShapeIndex=collision,
            baseVisualShapeIndex=visual,
            basePosition=CUBE_START,
            physicsClientId=c,
        )
        p.changeDynamics(self._cube, -1, lateralFriction=1.0, physicsClientId=c)
        for _ in range(SETTLE_STEPS):
            p.stepSimulation(physicsClientId=c)

    def initial_params(self, rng: np.random.Generator, n: int) -> np.ndarray:
        draws = rng.uniform(-GENE_LIMIT, GENE_LIMIT, size=(n, self.spec.param_count))
        return draws.astype(np.float32)

    def _control_step(self, target: np.ndarray) -> np.ndarray:
        """Aims the motors at ``target`` (7,), runs one control step of physics and returns
        the cube's (x, y)."""
        p, c = pybullet, self._client
        p.setJointMotorControlArray(
            self._arm,
            self._joints,
            p.POSITION_CONTROL,
            targetPositions=target,
            forces=self._forces,
            physicsClientId=c,
        )
        for _ in range(self.frame_skip):
            p.stepSimulation(physicsClientId=c)
        return np.array(p.getBasePositionAndOrientation(self._cube, physicsClientId=c)[0][:2])

    def _episode(self, targets: np.ndarray, track: np.ndarray | None) -> np.ndarray:
        """Runs one episode from the saved start; returns the cube's final (x, y)."""
        p, c = pybullet, self._client
        self._reset()
        (lo_x, hi_x), (lo_y, hi_y) = TABLE_REGION
        xy = np.array(CUBE_START[:2])
        end = self.steps - 1
        for t in range(self.steps):
            xy = self._control_step(targets[t])
            if track is not None:
                track[t] = xy
            if self.stop_at_border and not (lo_x <= xy[0] <= hi_x and lo_y <= xy[1] <= hi_y):
                end = t
                break
        if track is not None:
            track[end + 1 :] = xy
        for j in self._joints:
            p.resetJointState(self._arm, j, 0.0, 0.0, physicsClientId=c)
        return xy

    def rollout(self, params: np.ndarray, *, record: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """The cube's final (x, y) (B, 2) and, with ``record``, its (x, y) after every control
        step (B, steps, 2; the steps after the episode's end repeat the last one). The
        simulator is left in the last episode's final state, arm reset."""
        params = np.asarray(params, dtype=np.float32)
        if params.ndim != 2 or params.shape[1] != self.spec.param_count:
            raise ValueError(
                f"kuka policies have {self.spec.param_count} parameters, got {params.shape}"
            )
        self._connect()
        targets = joint_targets(params, self.limits, self.steps, self.spread)
        final = np.empty((len(params), 2))
        tracks = np.zeros((len(params), self.steps if record else 0, 2))
        for b in range(len(params)):
            final[b] = self._episode(targets[b], tracks[b] if record else None)
        return final, tracks

    def _frame(self) -> np.ndarray:
        p = pybullet
        _, _, rgba, _, _ = p.getCameraImage(
            FRAME_SHAPE[1],
            FRAME_SHAPE[0],
            viewMatrix=self._view,
            projectionMatrix=self._projection,
            renderer=p.ER_TINY_RENDERER,
            physicsClientId=self._client,
        )
        return np.asarray(rgba, dtype=np.uint8).reshape(FRAME_SHAPE[0], FRAME_SHAPE[1], 4)[..., :3]

    def render_goal(self, position: np.ndarray) -> np.ndarray:
        """The side view with the arm upright and the cube resting at ``position`` (x, y)."""
        p = pybullet
        self._connect()
        self._reset()
        (_, _, z), orientation = p.getBasePositionAndOrientation(
            self._cube, physicsClientId=self._client
        )
        x, y = (float(v) for v in position)
        p.resetBasePositionAndOrientation(
            self._cube, (x, y, z), orientation, physicsClientId=self._client
        )
        return self._frame()

    def arena_picture(self, size: int) -> np.ndarray:
        """The table seen from straight above over the bounds, with the cube at its start and the
        arm upright: (rows, size, 3) uint8, row ``r`` at y0 + (r + 0.5) / rows * (y1 - y0), the
        columns along x likewise (rows = size * 0.9, the bounds' aspect).

        From 20 m with a narrow field of view: TinyRenderer draws no orthographic projection, and
        at that distance the cube's top, 0.1 m above the table, is drawn 0.5 % too large."""
        p = pybullet
        self._connect()
        self._reset()
        (x0, x1), (y0, y1) = TABLE_REGION
        centre, height = [(x0 + x1) / 2, (y0 + y1) / 2], 20.0
        rows = max(1, int(round(size * (y1 - y0) / (x1 - x0))))
        _, _, rgba, _, _ = p.getCameraImage(
            size,
            rows,
            viewMatrix=p.computeViewMatrix([*centre, height], [*centre, 0.0], [0.0, 1.0, 0.0]),
            projectionMatrix=p.computeProjectionMatrixFOV(
                fov=float(np.degrees(2 * np.arctan((y1 - y0) / 2 / height))),
                aspect=(x1 - x0) / (y1 - y0),
                nearVal=height - 1.0,
                farVal=height + 1.0,
            ),
            renderer=p.ER_TINY_RENDERER,
            physicsClientId=self._client,
        )
        # the camera's image has +y at its top row
        return np.asarray(rgba, dtype=np.uint8).reshape(rows, size, 4)[::-1, :, :3].copy()

    def evaluate(self, params: np.ndarray) -> Outcome:
        params = np.asarray(params, dtype=np.float32)
        frames = np.empty((len(params), *FRAME_SHAPE), dtype=np.uint8)
        positions = np.empty((len(params), 2), dtype=np.float32)
        for b in range(len(params)):
            final, _ = self.rollout(params[b : b + 1])
            positions[b] = final[0]
            frames[b] = self._frame()
        return Outcome(frames=frames, positions=positions)

    def close(self) -> None:
        if self._client is not None:
            with contextlib.suppress(pybullet.error):
                pybullet.disconnect(physicsClientId=self._client)
            self._client = None
