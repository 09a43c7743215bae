"""MuJoCo as the simulated cell's physics: the model from a scene (mjcf), stepping and rendering it (physics).

Rendering is offscreen: on Linux without a display MuJoCo renders through EGL (``MUJOCO_GL``, read
when mujoco is first imported, so here, before it is).
"""

import os
import sys

if sys.platform.startswith("linux") and not os.environ.get("DISPLAY"):
    os.environ.setdefault("MUJOCO_GL", "egl")
