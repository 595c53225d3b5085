"""The Franka Panda in MuJoCo: the scene of the model shipped in ``gymnasium-robotics``."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # headless rendering; before MuJoCo's first import

from safe_envs.panda.env import PandaReachEnv

__all__ = ["PandaReachEnv"]
