"""The VTOL's rotors inside the certificate (issue 19): the rotor lag of the physical plant file
against the MuJoCo rig's rotor actuators (both files read), the envelope's watch of the rig's
time constant, and the fidelity of the lagged model (linearisation and trajectories)."""

import tomllib
import xml.etree.ElementTree as ET

import numpy as np
import pytest

import lpvctrl
from lpvctrl.model.plantfile import example_path
from sim.lpvfit import rel
from sim.scenes import MODELS_DIR
from helpers import zero_controller



def test_plant_file_lag_is_the_rigs_rotor():
    """The lag the plant file writes (rows 5-6 of A: -1/T, B2 = 1/T) is the dynprm of the rig's
    two rotor actuators in models/vtol/robot.xml (both files read as text), and the rig's
    measured step response reaches 63 % at that time."""
    from sim.robots import vtol as V

    d = tomllib.loads(example_path("vtol_physical").read_text())
    assert d["dimensions"]["n"] == 6 and d["dimensions"]["nu"] == 2
    A = np.array(d["matrices"]["A_a1"]["const"])
    B = np.array(d["matrices"]["B_a2"]["const"])
    T_plant = 1.0 / B[4, 0]
    np.testing.assert_allclose(A[4:, 4:], -np.eye(2) / T_plant)
    np.testing.assert_allclose(B[4:], np.eye(2) / T_plant)
    # the airframe's columns are the paper model's control derivatives (vtol.toml's B)
    paper = tomllib.loads(example_path("vtol").read_text())["matrices"]["B_a2"]
    np.testing.assert_allclose(A[:4, 4:], paper["const"])
    np.testing.assert_allclose(np.array(d["matrices"]["A_a1"]["rho"])[:4, 4:], paper["rho"])

    root = ET.parse(MODELS_DIR / "vtol" / "robot.xml").getroot()
    acts = {a.get("name"): a for a in root.iter("general")}
    assert set(V.ROTOR_ACTUATORS) <= set(acts)
    for name in V.ROTOR_ACTUATORS:
        a = acts[name]
        assert a.get("dyntype") == "filter" and float(a.get("gainprm")) == 0.0  # a lag, and no force of its own
        assert float(a.get("dynprm").split()[0]) == pytest.approx(T_plant, rel=1e-12)

    plant = lpvctrl.load_plant("vtol_physical")
    assert V.plant_rotor_lag(plant) == pytest.approx(T_plant) and V.plant_rotor_lag(lpvctrl.load_plant("vtol")) is None
    steps = V.rotor_steps(plant)
    for name in V.ROTOR_ACTUATORS:
        assert steps["actuators"][name]["t63_s"] == pytest.approx(T_plant, abs=1e-4)


def test_a_rotor_slower_than_the_plant_file_says_leaves_the_envelope():
    """The rig's rotors at the plant's 0.08 s are inside (actuator_time_constant); the same rig with
    its rotor twice as slow leaves the envelope at once, and its rotor state departs from the
    plant's lag model (a = u (1 - exp(-t / T)) under a step)."""
    from sim.closedloop import simulate
    from sim.exchange import default_exchange
    from sim.robots import get

    p = lpvctrl.load_plant("vtol_physical")
    c = zero_controller(p)
    runs = {}
    for slow in (1.0, 2.0):
        agents = get("vtol").scenario(2, p)
        assert agents.lag == pytest.approx(0.08) and agents.schedule == "common"
        agents.model.actuator_dynprm[:, 0] *= slow
        assert agents.actuator_time_constant() == pytest.approx(0.08 * slow)
        runs[slow] = simulate(agents, c, p, 0.3, exchange=default_exchange(0))
    q = {k: tr.envelope["quantities"]["actuator_time_constant"] for k, tr in runs.items()}
    assert q[1.0]["inside"] and q[1.0]["max"] == pytest.approx(0.08) and q[1.0]["bound"] == pytest.approx(0.08)
    assert not q[2.0]["inside"] and "actuator_time_constant" in runs[2.0].envelope["left"]
    assert runs[2.0].envelope["first_exit"] == 0.0
    assert "actuator_time_constant" not in runs[1.0].envelope["left"]
    assert "actuators" not in runs[1.0].not_covered  # the plant models the rotor
    assert runs[1.0].x.shape[-1] == 6  # the plant's state: the airframe and the rotor's lagged inputs

    # the rotor under a step command against the plant's lag, one and two time constants slow
    for slow, expect_close in ((1.0, True), (2.0, False)):
        agents = get("vtol").scenario(1, p)
        agents.model.actuator_dynprm[:, 0] *= slow
        import mujoco

        data = mujoco.MjData(agents.model)
        agents.reset(data, np.random.default_rng(0))
        agents.actuate(data, 0.0, np.array([[1.0, -0.5]]))
        h = agents.model.opt.timestep
        for k in range(40):
            agents.physics_substep(data, k * h)
            mujoco.mj_step(agents.model, data)
        model_a = np.array([1.0, -0.5]) * -np.expm1(-40 * h / 0.08)
        close = np.allclose(agents.iface.rotor(data)[0], model_a, rtol=1e-6)
        assert close == expect_close


def test_lagged_model_fidelity():
    """MuJoCo's rig (airframe and rotor actuators) linearised at trim equals the lagged plant's
    A(rho), B(rho) (central differences and one RK4 step), also outside the certified box where
    the matrices are affine; a small input through both gives the same trajectory, rotor states
    included; a rig whose rotor differs from the plant file's is seen by the same check."""
    from sim.robots import vtol as V

    p = lpvctrl.load_plant("vtol_physical")
    for rho in (0.0, 0.6825, 1.0):
        A, B = V.linearise(p, rho)
        assert A.shape == (6, 6) and B.shape == (6, 2)
        np.testing.assert_allclose(A, p.part("A_a1", [rho]), rtol=1e-6, atol=1e-7)
        np.testing.assert_allclose(B, p.part("B_a2", [rho]), rtol=1e-6, atol=1e-7)
    At, Bt = V.linearise_transition(p, 0.6825)
    assert rel(At, p.part("A_a1", [0.6825])) < 1e-5 and rel(Bt, p.part("B_a2", [0.6825])) < 1e-5
    rows = V.trajectory_errors(p, [1e-3, 1.0], seconds=0.5)
    assert rows[0]["rel_error"] < 1e-4 and len(rows[0]["max_abs_state"]) == 6
    assert rows[1]["rel_error"] > 10 * rows[0]["rel_error"]  # the nonlinearity grows with the amplitude

    rig = V._VtolRig(p)
    rig.model.actuator_dynprm[:, 0] = 0.04  # a faster rotor than the plant's: the check sees it
    A, B = V.linearise(p, 0.6825, rig=rig)
    assert rel(B, p.part("B_a2", [0.6825])) > 0.5


def test_rotor_share_of_the_physics_twin_difference():
    """The paper's plant (n = 4) has no rotor states: against its network twin the rig with the
    ideal rotor differs by the airspeed scheduling only (< 5 % of the peak), the rig with its rotor
    lag by more (what tests/test_sim_closedloop.py's wider VTOL bound is for), and says why."""
    from sim.closedloop import load_controller_for, run_scenario
    from sim.compare import compare, network_twin
    from sim.robots import get

    r = get("vtol")
    ctrl, plant = load_controller_for(r, None)
    out = {}
    for rotor in ("ideal", "lag"):
        traj = run_scenario(r, ctrl, 2, 3.5, plant=plant, rotor=rotor)
        out[rotor] = compare(traj, network_twin(traj, plant, ctrl), 1.0)["max_difference_relative_to_peak"]
        assert traj.not_covered["actuators"]["lag_s"] == (0.0 if rotor == "ideal" else pytest.approx(0.08))
    assert out["ideal"] < 0.05
    assert out["lag"] > 3 * out["ideal"]
