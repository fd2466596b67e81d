"""The registry's base: the :class:`Robot` contract every robot module subclasses, the checks
of a plant and a controller against a robot's plants, and the registry itself (:data:`ROBOTS`,
:func:`register`, :func:`get`, :func:`names`).

A module of its own so that the robot modules import it (``from .base import Robot, register``)
without importing the package :mod:`sim.robots`, which imports them (dm_control's suite does
the same with its ``base`` module). The contract is in :mod:`sim.robots`' docstring.
"""

from __future__ import annotations

import numpy as np

__all__ = ["Robot", "ROBOTS", "register", "get", "names", "interface_mismatch", "range_mismatch", "coverage_mismatch"]


class Robot:
    """One robot's interface to the generic pipeline (see the module docstring)."""

    name: str = ""
    plant: str = ""
    robot_file: str = ""
    env_file: str = ""
    model_dir: str | None = None
    defaults: dict = {"agents": 5, "seconds": 12.0, "render_seconds": 12.0, "compare_seconds": 10.0,
                      "demo_cases": [(5, 12.0)], "video": None, "video_gain": 1.0}
    #: whether the robot's physical plant (and rig) models its actuators; a robot that does not gets
    #: its certified runs labelled "certified except its actuators (not modelled)" (sim.closedloop.run_label)
    actuators_modelled: bool = True
    render_lift: float = 0.0
    render_edge_width: float = 0.35
    #: the geoms (names in the robot file) a formation of more than ``sim.scenes.FAR_VIEW_AGENTS``
    #: agents keeps: seen from far, the rest are sub-pixel and only cost physics time (MuJoCo poses
    #: every geom at every force evaluation); visual geoms only, the robot's inertia from its
    #: ``inertial`` (checked). None: every geom at any N
    far_view_geoms: tuple[str, ...] | None = None
    #: the plant the robot's physical controller is designed and certified for (a plant name or
    #: file with a ``[design]`` table), or None
    physical_plant: str | None = None
    #: scenario keywords a campaign may sweep (``sim.campaign.physics_task`` passes only these)
    scenario_axes: tuple[str, ...] = ()
    #: the demo's stress scenario (scenario keywords that take a certified run outside its
    #: envelope, e.g. ``{"push_force": (0.0, 1500.0)}``), or None: no stress run
    stress: dict | None = None
    #: further stress scenarios of the robot's own, by name (scenario keywords as ``stress``), e.g.
    #: the diffdrive's ``{"slip": {"tyre_friction": 0.05, ...}}``; the demo runs only ``stress``
    more_stress: dict = {}
    #: whether the physics-vs-network comparison (``sim.compare``) runs the physical controller
    #: (its network twin runs on the physical plant) rather than the paper plant's
    compare_physical: bool = False

    # ------------------------------------------------------------- plants and controllers
    def plants(self) -> dict:
        """{"paper": the robot's plant, "physical": its physical plant (when it has one)}, each
        plant file read once per process (again only when the reference or the file changes)."""
        return {role: self.load_plant(ref) for role, ref in (("paper", self.plant), ("physical", self.physical_plant))
                if ref}

    def load_plant(self, ref: str):
        """``lpvctrl.load_plant(ref)``, remembered on this robot: a name or a path read once, and
        read again when the file's size or modification time changes."""
        key = (ref, _file_stamp(ref))
        loaded = self.__dict__.setdefault("_plants", {})
        if key not in loaded:
            loaded[key] = _load_plant(ref)
        return loaded[key]

    def plant_role(self, plant) -> str:
        """Which of the robot's plants (:meth:`plants`) ``plant`` has the LPV interface of, by
        content: "physical" or "paper". The interface is what the physics realises: the
        dimensions n, nw, nu, ny, the parameter names, the dynamics and measurement blocks (A, B,
        C2, D2) and the delay tau(rho); the performance weights (C1, D1) are free. ValueError
        naming the first field that does not fit otherwise. The physical plant is tried first; a
        plant with its interface must also span its box, rates and tau_bar to run as it."""
        why = {}
        for role, ref in reversed(list(self.plants().items())):  # the physical plant first
            bad = interface_mismatch(plant, ref) or range_mismatch(plant, ref)
            if bad is None:
                return role
            why[role] = f"{bad} (against {ref.name!r})"
        raise ValueError(f"plant {plant.name!r} does not have robot {self.name!r}'s LPV interface: "
                         + "; ".join(f"{r}: {w}" for r, w in why.items()))

    def check_controller(self, ctrl, plant) -> str:
        """The role of ``plant`` (:meth:`plant_role`) once ``ctrl``'s certificate is checked to
        cover what the robot's run of that plant needs: the box, rates and tau_bar of the robot's
        plant, and its ``[design]`` delay rate and mismatch. ValueError naming the field otherwise."""
        role = self.plant_role(plant)
        ref = self.plants()[role]
        bad = coverage_mismatch(ctrl, plant, ref)
        if bad is not None:
            raise ValueError(f"controller for {ctrl.plant_name!r} on robot {self.name!r}: {bad}")
        return role

    # ------------------------------------------------------------- scene
    def anchors(self, n: int) -> np.ndarray:
        """(n, 3) attachment positions; default all at the origin."""
        return np.zeros((n, 3))

    def interface(self, model, n_agents: int, plant=None, **kw):
        """The robot's LPV interface for ``n_agents`` agents of a compiled scene ``model``."""
        raise NotImplementedError(f"robot {self.name!r}: interface() not implemented")

    # ------------------------------------------------------------- closed loop
    def scenario(self, n_agents: int, plant, **kw):
        raise NotImplementedError(f"robot {self.name!r}: scenario() not implemented")

    def disturbance_start(self, events: dict) -> float:
        raise NotImplementedError(f"robot {self.name!r}: disturbance_start() not implemented")

    def input_limits(self, agents):
        """(nu,) limits |u_k| of the LPV input u (its own units) in the scenario ``agents``, or
        None when the robot models none (default)."""
        return None

    def default(self, key: str):
        """A CLI default (the class's ``defaults`` over the base's)."""
        d = dict(Robot.defaults)
        d.update(self.defaults)
        return d[key]

    # ------------------------------------------------------------- network twin
    def compare_kwargs(self) -> dict:
        return {}

    def network_inputs(self, traj, model, plant):
        raise NotImplementedError(f"robot {self.name!r}: network_inputs() not implemented")

    # ------------------------------------------------------------- fidelity
    def fidelity_report(self, plant, quick: bool = False) -> dict:
        raise NotImplementedError(f"robot {self.name!r}: fidelity_report() not implemented")

    def fidelity_plot(self, rep: dict, ax_lin, ax_traj) -> None:
        raise NotImplementedError(f"robot {self.name!r}: fidelity_plot() not implemented")

    # ------------------------------------------------------------- rendering
    def camera(self, traj):
        raise NotImplementedError(f"robot {self.name!r}: camera() not implemented")

    def follow(self, cam, positions: np.ndarray) -> None:
        """Per-frame camera update from the agents' positions (N, 3); default: none."""

    def render_view(self, model, traj, gain: float = 1.0):
        """The video's view of ``traj`` on ``model``: a :class:`sim.view.RobotView` (camera,
        displayed pose, extra geometry and notes per frame). Default: :meth:`camera` and
        :meth:`follow`, the recorded pose, no visual gain (``gain`` other than 1 is an error)."""
        from ..view import RobotView

        return RobotView(self, model, traj, gain)

    def __repr__(self) -> str:
        return f"<robot {self.name!r}: plant {self.plant!r}, {self.robot_file}>"


_INTERFACE_PARTS = ("A_a1", "A_b1", "A_a2", "A_b2", "B_a1", "B_b1", "B_a2", "B_b2",
                    "C_a21", "C_b21", "C_a22", "C_b22", "D_a21", "D_b21")


def _load_plant(name):
    import lpvctrl

    return lpvctrl.load_plant(name)


def _file_stamp(ref: str):
    """(size, mtime_ns) of the plant file ``ref`` names (an example's own file, or a path), or None."""
    import os

    from lpvctrl.model.plantfile import EXAMPLES, example_path

    path = example_path(ref) if ref in EXAMPLES else ref
    try:
        st = os.stat(path)
    except (OSError, TypeError, ValueError):
        return None
    return st.st_size, st.st_mtime_ns


def interface_mismatch(plant, ref) -> str | None:
    """The first field in which ``plant``'s LPV interface differs from ``ref``'s (None: it fits)."""
    for k in ("n", "nw", "nu", "ny"):
        if plant.dims[k] != ref.dims[k]:
            return f"dimensions.{k} = {plant.dims[k]}, expected {ref.dims[k]}"
    if tuple(plant.params) != tuple(ref.params):
        return f"parameters.names = {list(plant.params)}, expected {list(ref.params)}"
    for key in _INTERFACE_PARTS:
        a, b = np.asarray(plant.parts[key]), np.asarray(ref.parts[key])
        if not np.allclose(a, b, rtol=1e-9, atol=1e-12):
            return f"matrices.{key} differs (max |difference| {float(np.max(np.abs(a - b))):.3g})"
    if not (np.isclose(plant.delay.tau0, ref.delay.tau0) and np.allclose(plant.delay.grad, ref.delay.grad)):
        return (f"delay.tau0/grad = {plant.delay.tau0:g}/{plant.delay.grad.tolist()}, expected "
                f"{ref.delay.tau0:g}/{ref.delay.grad.tolist()} (the exchange's transport delay)")
    return None


def range_mismatch(plant, ref) -> str | None:
    """The first of box, rates, tau_bar in which ``plant`` does not span ``ref``'s (None: it does)."""
    tol = 1e-9
    for j, nm in enumerate(ref.params):
        if plant.box.lower[j] > ref.box.lower[j] + tol or plant.box.upper[j] < ref.box.upper[j] - tol:
            return (f"parameters: {nm} in [{plant.box.lower[j]:g}, {plant.box.upper[j]:g}], expected a box "
                    f"containing [{ref.box.lower[j]:g}, {ref.box.upper[j]:g}]")
        if plant.box.rate[j] < ref.box.rate[j] - tol:
            return f"parameters.rate of {nm} = {plant.box.rate[j]:g}, expected >= {ref.box.rate[j]:g}"
    if plant.delay.tau_bar < ref.delay.tau_bar - tol:
        return f"delay.tau_bar = {plant.delay.tau_bar:g}, expected >= {ref.delay.tau_bar:g}"
    return None


def coverage_mismatch(ctrl, plant, ref) -> str | None:
    """The first thing the robot's run of ``ref`` needs that ``ctrl``'s certificate does not cover."""
    from ..envelope import coverage_of

    cov = coverage_of(ctrl, plant)
    tol = 1e-9
    lo, hi = np.asarray(cov["box"]["lower"], float), np.asarray(cov["box"]["upper"], float)
    for j, nm in enumerate(ref.params):
        if lo[j] > ref.box.lower[j] + tol or hi[j] < ref.box.upper[j] - tol:
            return (f"its certificate covers {nm} in [{lo[j]:g}, {hi[j]:g}] (coverage.box), the run needs "
                    f"[{ref.box.lower[j]:g}, {ref.box.upper[j]:g}] (parameters.lower/upper of {ref.name!r})")
        if float(cov["rate"][j]) < float(ref.box.rate[j]) - tol:
            return (f"its certificate covers |d{nm}/dt| <= {cov['rate'][j]:g} (coverage.rate), the run needs "
                    f"{ref.box.rate[j]:g} (parameters.rate of {ref.name!r})")
    if float(cov["tau_bar"]) < ref.delay.tau_bar - tol:
        return (f"its certificate covers tau <= {cov['tau_bar']:g} s (coverage.tau_bar), the run needs "
                f"{ref.delay.tau_bar:g} s (delay.tau_bar of {ref.name!r})")
    d = ref.design
    need = (np.inf if d.delay_rate == "any" else float(np.abs(ref.delay.grad) @ ref.box.rate)
            if d.delay_rate == "grad" else float(d.delay_rate))
    if float(cov["delay_rate"]) < need - tol:
        have = "inf (any)" if np.isinf(cov["delay_rate"]) else f"{cov['delay_rate']:g}"
        return (f"its certificate covers |tau_dot| <= {have} (coverage.delay_rate), the run needs "
                f"{'any rate' if np.isinf(need) else f'{need:g}'} (design.delay_rate = {d.delay_rate!r} of "
                f"{ref.name!r}); synthesise it with `lpvctrl synth PLANT_FILE` and that file's [design] table")
    if d.mismatch is not None and any(d.mismatch):
        have = np.asarray(cov["mismatch"], float)
        if np.any(have < np.asarray(d.mismatch) - tol):
            return (f"its certificate covers a scheduling mismatch {have.tolist()} (coverage.mismatch), the run "
                    f"needs {list(d.mismatch)} (design.mismatch of {ref.name!r})")
        want_in = "plant" if d.controller_rho == "common" else "plant and controller"
        if cov["mismatch_in"] != want_in:
            return (f"its certificate covers the mismatch in the {cov['mismatch_in']} (coverage.controller_rho), "
                    f"the run needs it in the {want_in} (design.controller_rho = {d.controller_rho!r} of {ref.name!r})")
    return None


#: name -> Robot, filled by the robot modules at import
ROBOTS: dict[str, Robot] = {}


def register(robot: Robot) -> Robot:
    """Add ``robot`` to the registry (its ``name`` must be new and non-empty); returns it."""
    if not isinstance(robot, Robot):
        raise TypeError(f"register: expected a sim.robots.Robot instance, got {type(robot).__name__}")
    if not robot.name or not robot.plant or not robot.robot_file or not robot.env_file:
        raise ValueError(f"register: robot {robot.name!r} must set name, plant, robot_file and env_file")
    if robot.name in ROBOTS and type(ROBOTS[robot.name]) is not type(robot):
        raise ValueError(f"register: robot name {robot.name!r} is already registered")
    ROBOTS[robot.name] = robot
    return robot


def names() -> list[str]:
    """Registered robot names, sorted."""
    return sorted(ROBOTS)


def get(name) -> Robot:
    """The registered robot ``name`` (a Robot passes through); ValueError listing the names."""
    if isinstance(name, Robot):
        return name
    try:
        return ROBOTS[name]
    except (KeyError, TypeError):
        raise ValueError(f"robot: expected one of {names()}, got {name!r}") from None
