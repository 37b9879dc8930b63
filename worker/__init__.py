"""Workers: claim an episode, build the world, serve the API to one program, judge, record."""

import os

# Headless rendering on the CPU; chosen here, before any worker module imports mujoco.
os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])
