"""screwgraph: online estimation of articulated objects with factor graphs."""

import os as _os

# MuJoCo picks its OpenGL backend when it is first imported. Offscreen EGL works on headless machines
# (CI, servers) and on desktops; a user's own MUJOCO_GL setting wins.
_os.environ.setdefault("MUJOCO_GL", "egl")

__version__ = "0.1.0"
