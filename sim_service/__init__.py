"""The MuJoCo simulator: the robot every user has on day one, scenes and tasks, and the service that
puts them on the bus."""

import os

# Offscreen rendering on the CPU: EGL (Mesa llvmpipe) works on these machines, osmesa does not. MuJoCo
# reads this when it is first imported, so it is set before anything in this package imports it.
os.environ.setdefault("MUJOCO_GL", "egl")
