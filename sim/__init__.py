"""MuJoCo side of the project: robot models, the LPV interface to rigid bodies, the physics
closed loop with delayed neighbour exchange, fidelity checks and rendering.

Uses only lpvctrl's public names. Off-screen rendering needs an OpenGL backend chosen before
MuJoCo's GL module loads: when MUJOCO_GL is unset, importing ``sim`` selects EGL (works headless,
Mesa on a CPU or the GPU driver).
"""

import os as _os

_os.environ.setdefault("MUJOCO_GL", "egl")
