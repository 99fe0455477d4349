"""rtvla: a real-time runtime for flow-matching vision-language-action policies."""

import os as _os

# MuJoCo picks its OpenGL platform when `mujoco` is first imported; rtvla renders headless,
# so choose EGL before any rtvla module can import mujoco (a user's own MUJOCO_GL wins).
_os.environ.setdefault("MUJOCO_GL", "egl")

__version__ = "0.1.0"
