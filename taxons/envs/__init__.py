"""The simulated worlds: the environment protocol and its registry, the hard maze, the ant
(MuJoCo), the KUKA arm (pybullet) and the gymnasium adapter. Imports only ``taxons.util``.
"""

from taxons.util.exports import lazy_exports

_EXPORTS = {
    "Environment": "taxons.envs.environment",
    "EnvironmentSpec": "taxons.envs.environment",
    "Outcome": "taxons.envs.environment",
    "make_environment": "taxons.envs.environment",
    "register": "taxons.envs.environment",
    "registered_environments": "taxons.envs.environment",
    "HardMaze": "taxons.envs.maze",
    "Ant": "taxons.envs.ant",
    "Kuka": "taxons.envs.kuka",
    "GymEnvironment": "taxons.envs.gym",
}
__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
