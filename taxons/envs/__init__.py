"""The simulated worlds: the environment protocol and its registry, the hard maze, the ant
(MuJoCo), the KUKA arm (pybullet) and the gymnasium adapter. Imports only ``taxons.util``.
"""
