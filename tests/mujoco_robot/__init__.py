"""The MuJoCo-robot tests (headless rendering: EGL, set before MuJoCo's first import)."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")
