"""MuJoCo side of the project: robot models, the LPV interface to rigid bodies, the physics
closed loop with delayed neighbour exchange, fidelity checks and rendering.

Uses only lpvctrl's public names. Robots live in :mod:`sim.robots` (one module each, a
registry). ``import sim`` imports nothing heavy (no MuJoCo); the entry points
(``python -m sim.<module>``) choose the OpenGL backend (MUJOCO_GL=egl unless set) before MuJoCo
loads; a program that imports ``sim`` modules and renders sets MUJOCO_GL itself first.
"""
