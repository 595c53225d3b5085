"""Specs for robots this package did not write: the model, the cover and the rows from MuJoCo."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # headless rendering; before MuJoCo's first import
