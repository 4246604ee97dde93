"""Test-session set-up: MuJoCo's offscreen backend must be chosen before anything imports mujoco."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")
