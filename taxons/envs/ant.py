"""The four-legged ant of the paper, in MuJoCo, driven by sinusoidal movement primitives.

The model (``taxons/envs/assets/ant.xml``) is the standard ant (torso sphere of radius 0.25 m, four
legs of two hinge joints each, motors of gear 150 with controls in [-1, 1]) on a 7 m x 7 m floor,
simulated as gymnasium's ant: RK4 at 0.01 s per physics step, ``frame_skip`` (5) physics steps
per control step. ``integrator = "euler"`` steps 3.7x faster, and random gaits then end about
20% nearer their start (``python -m benchmarks.ant_integrator``).

Controller: a sinusoidal dynamic movement primitive per joint, ``u_j(t) = clip(a_j sin(2 pi t /
T_j + phi_j), -1, 1)`` with ``t`` the control step. The 24 parameters are three genes per joint,
all kept in [-5, 5] by the mutation: the amplitudes ``a`` (genes 0-7, used as they are, as in the
paper's code; the prior is N(0, 1)), the periods ``T = 10 + 4 (g + 5)`` control steps (genes 8-15,
so T spans the code's 10 to 50 steps) and the phases ``phi = pi g / 5`` (genes 16-23; the
paper's code had none, so every joint started in phase, which leaves out gaits whose legs
alternate).

Episode: ``steps`` (500) control steps, or until the torso reaches |x| = 3 m or |y| = 3 m (the
paper's code's arena; the paper's text calls it 3 m x 3 m). The ground truth is the torso's
final (x, y), and coverage is measured over [-3.5, 3.5]^2, as in the code. The final observation
is a 64x64 RGB view from the camera straight above the origin (60 degree field of view, which
sees the whole floor). From its standard 6.4 m that view is +-3.7 m at the floor and about +-3.35 m
at the torso's height, so an ant stopped at the 3 m border has its legs cut off by the frame's
edge; ``camera_height`` raises the camera (and widens the floor to fill the view) for a view in
which the whole ant shows wherever it stops.

The controls depend only on time, so each episode is rolled out with ``mujoco.rollout`` in C
(one thread per worker process), ``SEGMENT`` control steps at a time, and stops after the
segment in which the torso reaches the border: the physics after the episode's end is never
run (random gaits end there in 40 % of episodes, after 394 of 500 steps on average). The
segments carry the solver's warm start from one to the next, so the states are those of one
uninterrupted rollout to the bit, and so are those of the same episode stepped from Python
(``rollout=False``); tests check both, and ``benchmarks/ant_episode.py`` measures the speed.
"""

from __future__ import annotations

import copy
import os

# MuJoCo picks its GL back end when first imported; headless workers need EGL.
os.environ.setdefault("MUJOCO_GL", "egl")

from importlib import resources  # noqa: E402

import mujoco  # noqa: E402
import mujoco.rollout  # noqa: E402
import numpy as np  # noqa: E402

from taxons.envs.environment import FRAME_SHAPE, EnvironmentSpec, Outcome  # noqa: E402

__all__ = ["Ant", "dmp_controls"]

N_JOINTS = 8
PARAM_COUNT = 3 * N_JOINTS
ARENA = 3.0
BOUNDS = np.array([[-3.5, 3.5], [-3.5, 3.5]])
PERIOD_MIN, PERIOD_MAX = 10.0, 50.0
GENE_LIMIT = 5.0
_STATE = mujoco.mjtState.mjSTATE_FULLPHYSICS
INTEGRATORS = {
    "rk4": mujoco.mjtIntegrator.mjINT_RK4,
    "euler": mujoco.mjtIntegrator.mjINT_EULER,
    "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
}
#: control steps rolled out in C at a time: an episode stops after the segment in which the
#: torso reaches the border (10 to 100 measured alike, within the noise of
#: ``python -m benchmarks.ant_episode``)
SEGMENT = 25
#: the "top" camera's height in the model (m) and its field of view (degrees)
CAMERA_HEIGHT = 6.4
CAMERA_FOVY = 60.0


def dmp_controls(params: np.ndarray, steps: int) -> np.ndarray:
    """The controls (B, steps, 8) of each policy in ``params`` (B, 24), one row per control step."""
    params = np.asarray(params, dtype=np.float64)
    amplitude = params[:, :N_JOINTS]
    period = PERIOD_MIN + (PERIOD_MAX - PERIOD_MIN) * (params[:, N_JOINTS : 2 * N_JOINTS] + 5) / 10
    phase = np.pi * params[:, 2 * N_JOINTS :] / GENE_LIMIT
    t = np.arange(steps, dtype=np.float64)[None, :, None]
    wave = np.sin(2 * np.pi * t / period[:, None, :] + phase[:, None, :])
    return np.clip(amplitude[:, None, :] * wave, -1.0, 1.0)


class Ant:
    """The ant environment (registered as ``"ant"``).

    Args:
        steps: episode length in control steps (the paper: 500).
        frame_skip: physics steps of 0.01 s per control step.
        rollout: roll the batch out with ``mujoco.rollout`` (True) or step it from Python.
        integrator: ``"rk4"`` (the standard ant's), ``"euler"`` (MuJoCo's default) or
            ``"implicitfast"``.
        timestep: seconds of one physics step (the standard ant's 0.01). A control step lasts
            ``frame_skip * timestep``; ``timestep = 0.025`` with ``frame_skip = 2`` keeps the
            standard 0.05 s with 2.5x fewer RK4 steps (2.4x cheaper); random gaits end as
            with the standard ant's, but NS covers 0.4 points more at 100 generations (p =
            0.027 over 5 seeds, docs/notebook/README.md), so it is an option, not the default.
        camera_height: metres above the floor of the top camera that takes the final frame
            (the standard 6.4). Higher, the frame sees farther than the floor's 3.5 m, and the
            floor is drawn out to the edge of the view; cameras do not touch the physics, so
            the episodes are the same to the bit, only the frames change.
    """

    #: positions in metres, y up (as the top camera shows them)
    position_units = "m"
    #: where every episode starts: the torso over the origin
    start_position = (0.0, 0.0)
    #: how plots draw the arena: the floor's colour over the bounds, and the square at which
    #: an episode ends
    floor_colour = (230, 230, 230)
    end_region = ((-ARENA, ARENA), (-ARENA, ARENA))

    def __init__(
        self,
        *,
        steps: int = 500,
        frame_skip: int = 5,
        rollout: bool = True,
        integrator: str = "rk4",
        timestep: float = 0.01,
        camera_height: float = CAMERA_HEIGHT,
    ):
        for key, value in (("steps", steps), ("frame_skip", frame_skip)):
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ValueError(f"environment.{key} must be a positive integer, got {value!r}")
        if not isinstance(rollout, bool):
            raise ValueError(f"environment.rollout must be true or false, got {rollout!r}")
        if (
            isinstance(timestep, bool)
            or not isinstance(timestep, (int, float))
            or not (0 < timestep <= 0.05)
        ):
            raise ValueError(f"environment.timestep must be in (0, 0.05] s, got {timestep!r}")
        if (
            isinstance(camera_height, bool)
            or not isinstance(camera_height, (int, float))
            or not (1.0 <= camera_height <= 50.0)
        ):
            raise ValueError(
                f"environment.camera_height must be in [1, 50] m, got {camera_height!r}"
            )
        if integrator not in INTEGRATORS:
            raise ValueError(
                f"environment.integrator must be one of {sorted(INTEGRATORS)}, got {integrator!r}"
            )
        self.steps = steps
        self.frame_skip = frame_skip
        self.use_rollout = rollout
        self.spec = EnvironmentSpec(
            name="ant", param_count=PARAM_COUNT, bounds=BOUNDS.copy(), param_limit=GENE_LIMIT
        )
        xml = resources.files("taxons.envs").joinpath("assets/ant.xml").read_text()
        self.model = mujoco.MjModel.from_xml_string(xml)
        self.model.opt.integrator = INTEGRATORS[integrator]
        self.model.opt.timestep = float(timestep)
        if camera_height != CAMERA_HEIGHT:
            self._raise_camera(float(camera_height))
        self.data = mujoco.MjData(self.model)
        mujoco.mj_resetData(self.model, self.data)
        self.initial_state = np.empty(mujoco.mj_stateSize(self.model, _STATE))
        mujoco.mj_getState(self.model, self.data, self.initial_state, _STATE)
        self._renderer: mujoco.Renderer | None = None

    def _raise_camera(self, height: float) -> None:
        """Puts the top camera ``height`` m up and draws the floor out to what it sees; a
        plane collides as an infinite one whatever its size, so no contact changes."""
        m = self.model
        top = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, "top")
        floor = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "floor")
        m.cam_pos[top, 2] = height
        seen = height * np.tan(np.radians(CAMERA_FOVY / 2))
        m.geom_size[floor, :2] = np.maximum(m.geom_size[floor, :2], seen + 0.5)

    def initial_params(self, rng: np.random.Generator, n: int) -> np.ndarray:
        amplitude = np.clip(rng.normal(0.0, 1.0, size=(n, N_JOINTS)), -GENE_LIMIT, GENE_LIMIT)
        period_phase = rng.uniform(-GENE_LIMIT, GENE_LIMIT, size=(n, 2 * N_JOINTS))
        return np.concatenate([amplitude, period_phase], axis=1).astype(np.float32)

    def _check(self, params: np.ndarray) -> np.ndarray:
        params = np.asarray(params, dtype=np.float32)
        if params.ndim != 2 or params.shape[1] != PARAM_COUNT:
            raise ValueError(f"ant policies have {PARAM_COUNT} parameters, got {params.shape}")
        return params

    def _stepped(self, controls: np.ndarray) -> np.ndarray:
        """Every control step's full physics state of one episode stepped from Python, to its
        last step (steps, nstate): the reference the C rollout is tested against."""
        m, d = self.model, self.data
        states = np.empty((self.steps, len(self.initial_state)))
        mujoco.mj_resetData(m, d)
        for k in range(self.steps * self.frame_skip):
            d.ctrl[:] = controls[k]
            mujoco.mj_step(m, d)
            if k % self.frame_skip == self.frame_skip - 1:
                mujoco.mj_getState(m, d, states[k // self.frame_skip], _STATE)
        return states

    def _rolled_out(self, controls: np.ndarray) -> np.ndarray:
        """The control steps' states of one episode in C, ``SEGMENT`` control steps at a time,
        up to the first segment in which the torso reaches the border (n, nstate).

        Each segment starts from the last one's state and its solver warm start
        (``qacc_warmstart``, which the state leaves out), so the states are those of one
        uninterrupted rollout to the bit; the steps after the episode's end are never run.
        """
        m, d, fs = self.model, self.data, self.frame_skip
        state, warm = self.initial_state[None], np.zeros((1, m.nv))
        pieces = []
        for start in range(0, self.steps, SEGMENT):
            stop = min(start + SEGMENT, self.steps)
            states, _ = mujoco.rollout.rollout(
                m, d, state, controls[None, start * fs : stop * fs], initial_warmstart=warm
            )
            pieces.append(states[0, fs - 1 :: fs])
            if np.any(np.abs(pieces[-1][:, 1:3]) >= ARENA):
                break
            state, warm = states[:, -1], d.qacc_warmstart[None].copy()
        return np.concatenate(pieces)

    def rollout(self, params: np.ndarray, *, record: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """Final states (B, nstate) and, with ``record``, the torso's (x, y) after each control
        step up to the episode's end (B, steps, 2; the steps after the end repeat the last one).
        """
        params = self._check(params)
        controls = np.repeat(dmp_controls(params, self.steps), self.frame_skip, axis=1)
        final = np.zeros((len(params), len(self.initial_state)))
        track = np.zeros((len(params), self.steps if record else 0, 2))
        for b in range(len(params)):
            states = (self._rolled_out if self.use_rollout else self._stepped)(controls[b])
            # the state is (time, qpos, qvel, act); qpos starts with x, y
            xy = states[:, 1:3]
            out = np.any(np.abs(xy) >= ARENA, axis=1)
            end = int(out.argmax()) if out.any() else self.steps - 1
            final[b] = states[end]
            if record:
                track[b, : end + 1] = xy[: end + 1]
                track[b, end + 1 :] = xy[end]
        return final, track

    def render(self, states: np.ndarray) -> np.ndarray:
        """The 64x64 top view of each full physics state in ``states`` (B, nstate)."""
        if self._renderer is None:
            self._renderer = mujoco.Renderer(self.model, FRAME_SHAPE[0], FRAME_SHAPE[1])
        frames = np.empty((len(states), *FRAME_SHAPE), dtype=np.uint8)
        for b, state in enumerate(states):
            mujoco.mj_setState(self.model, self.data, state, _STATE)
            mujoco.mj_forward(self.model, self.data)
            self._renderer.update_scene(self.data, camera="top")
            frames[b] = self._renderer.render()
        return frames

    def render_goal(self, position: np.ndarray) -> np.ndarray:
        """The top view with the ant, in its initial pose, standing at ``position`` (x, y)."""
        state = self.initial_state.copy()
        state[1:3] = position  # the state is (time, qpos, ...): qpos starts with x, y, z
        state[3] = 0.55  # about the torso's height when the ant stands
        return self.render(state[None])[0]

    def arena_picture(self, size: int) -> np.ndarray:
        """The floor seen from straight above over the bounds, with the ant in its start pose:
        (size, size, 3) uint8, row ``r`` at y = -3.5 + (r + 0.5) * 7 / size, the columns along x
        likewise. The "top" camera made orthographic, on a copy of the model."""
        model = copy.deepcopy(self.model)
        top = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, "top")
        model.cam_projection[top] = mujoco.mjtProjection.mjPROJ_ORTHOGRAPHIC
        model.cam_fovy[top] = BOUNDS[1, 1] - BOUNDS[1, 0]  # orthographic: the extent in m
        model.vis.global_.offwidth = model.vis.global_.offheight = size
        data = mujoco.MjData(model)
        mujoco.mj_setState(model, data, self.initial_state, _STATE)
        mujoco.mj_forward(model, data)
        with mujoco.Renderer(model, size, size) as renderer:
            renderer.update_scene(data, camera="top")
            picture = renderer.render()
        return picture[::-1].copy()  # the camera's image has +y at its top row

    def evaluate(self, params: np.ndarray) -> Outcome:
        final, _ = self.rollout(params)
        return Outcome(frames=self.render(final), positions=final[:, 1:3].astype(np.float32))

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
