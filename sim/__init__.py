"""MuJoCo side of the project: robot models, the LPV interface to rigid bodies, the physics
closed loop with delayed neighbour exchange, fidelity checks and rendering.

Uses only lpvctrl's public names. Three floors, imports pointing down: the engine floor that
names no robot (:mod:`sim.loop`, :mod:`sim.lpvfit`, :mod:`sim.view`, :mod:`sim.scenes`,
:mod:`sim.exchange`, :mod:`sim.envelope`, :mod:`sim.metrics`, :mod:`sim.panel`,
:mod:`sim.recording`); the robots (one module each) and their registry :mod:`sim.robots`; the
entry points on top (closedloop, render, fidelity, compare, demo, campaign, envs), which resolve
a robot's name once. ``import sim`` imports nothing heavy (no MuJoCo); the entry points
(``python -m sim.<module>``) choose the OpenGL backend (MUJOCO_GL=egl unless set) before MuJoCo
loads; a program that imports ``sim`` modules and renders sets MUJOCO_GL itself first.
"""
