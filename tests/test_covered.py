"""Certified means covered (issue 19): the controllers' zero-order hold in the whole-box certificate
and in the synthesis, against closed forms (a sampled scalar loop) and second computations."""

import numpy as np
import pytest

import lpvctrl
from lpvctrl.certify import hold_certificate
from lpvctrl.lmi.hold import hold_analysis, split_loop
from lpvctrl.lmi.lifted import _closed_loop_blocks
from lpvctrl.lmi.solvers import Infeasible, SolverFailed
from lpvctrl.model.controller import Controller
from lpvctrl.model.plantfile import plant_from_dict
from helpers import zero_controller

RING5 = [[1.0, -0.5, 0.0, 0.0, -0.5], [-0.5, 1.0, -0.5, 0.0, 0.0], [0.0, -0.5, 1.0, -0.5, 0.0],
         [0.0, 0.0, -0.5, 1.0, -0.5], [-0.5, 0.0, 0.0, -0.5, 1.0]]


def _scalar_plant(lower=0.0, upper=0.5, a_rho=1.0, tau_bar=0.05):
    """x_i' = rho x_i + u_i + w_i, y_i = x_i, z_i = (x_i, 0.1 u_i): one state per agent."""
    return plant_from_dict({
        "format": "lpvctrl-plant/1", "name": "scalar_hold", "description": "test",
        "dimensions": {"n": 1, "nw": 1, "nu": 1, "nz": 2, "ny": 1},
        "parameters": {"names": ["rho"], "lower": [lower], "upper": [upper], "rate": [0.1]},
        "delay": {"tau0": 0.0, "grad": [0.0], "tau_bar": tau_bar},
        "patterns": {"lambda_range": [0.0, 2.0], "names": ["ring"], "matrices": [RING5]},
        "matrices": {"A_a1": {"const": [[0.0]], "rho": [[a_rho]]}, "B_a1": {"const": [[1.0]]},
                     "B_a2": {"const": [[1.0]]}, "C_a11": {"const": [[1.0], [0.0]]},
                     "D_a12": {"const": [[0.0], [0.1]]}, "C_a21": {"const": [[1.0]]}},
    })


def _static_gain(plant, k):
    """u_i = -k y_i (the controller state is decoupled: Ma = -1, no neighbour term)."""
    z = np.zeros((2, 1, 1))
    ma = z.copy()
    ma[0] = -1.0
    da = z.copy()
    da[0] = -k
    return Controller(plant.name, tuple(plant.params), plant.box.lower, plant.box.upper,
                      {"Ma": ma, "Mb": z, "Ba": z, "Ca": z, "Cb": z, "Da": da})


def _slot_plant_without_servos():
    """unicycle_physical as it was before it modelled its servos: x' = Omega J x + diag(1, d)(u + w)."""
    import tomllib

    from lpvctrl.model.plantfile import example_path

    d = tomllib.loads(example_path("unicycle_physical").read_text())
    d["dimensions"].update(n=2, ny=2)
    B = [[1.0, 0.0], [0.0, 0.1]]
    d["matrices"] = {"A_a1": {"const": [[0.0, 0.0], [0.0, 0.0]], "Omega": [[0.0, 1.0], [-1.0, 0.0]]},
                     "B_a1": {"const": B}, "B_a2": {"const": B}, "C_a11": {"const": [[1.0, 0.0], [0.0, 1.0]]},
                     "C_b12": {"const": [[1.0, 0.0], [0.0, 1.0]]}, "D_a12": {"const": [[0.1, 0.0], [0.0, 0.1]]},
                     "C_a21": {"const": [[1.0, 0.0], [0.0, 1.0]]}}
    return plant_from_dict(d)


def _refused(plant, ctrl, hold, **kw):
    try:
        a = hold_analysis(plant, ctrl, hold, **kw)
    except (Infeasible, SolverFailed):
        return True
    return not a.holds


def test_split_loop_adds_up_to_the_closed_loop():
    """Ac + Ah, Cc + Ch are MATH §2's A1, C1 (and A2, B, C2, D unchanged), for a synthesised controller."""
    p = lpvctrl.load_plant("vtol_physical")
    rng = np.random.default_rng(3)
    n, nu, ny = p.n, p.nu, p.ny
    g = {"Ma": rng.normal(size=(n, n)), "Mb": rng.normal(size=(n, n)), "Ba": rng.normal(size=(n, ny)),
         "Ca": rng.normal(size=(nu, n)), "Cb": rng.normal(size=(nu, n)), "Da": rng.normal(size=(nu, ny))}
    for lam in (0.0, 1.3):
        md = p.modal(np.array([0.7]), lam)
        Ac, A2, Ah, B, Cc, C2, Ch, D = split_loop(md, g, lam)
        A1r, A2r, Br, C1r, C2r, Dr = _closed_loop_blocks(md, g, lam)
        for got, want in ((Ac + Ah, A1r), (A2, A2r), (B, Br), (Cc + Ch, C1r), (C2, C2r), (D, Dr)):
            np.testing.assert_allclose(got, want, atol=1e-12)
        # the held part is exactly the local feedback through the controller's output and Ba y
        assert np.allclose(Ac[:n, n:], 0) and np.allclose(Ah[n:, n:], 0)


def test_sampled_scalar_loop_closed_form():
    """x' = -k x(t_k) (held over T): x_{k+1} = (1 - kT) x_k, unstable for kT >= 2 whatever the
    certificate; the continuous loop x' = -k x is stable for every k > 0. With k T = 2.5 the hold
    certificate must refuse a controller that the unheld (Q = 0, whole box) certificate accepts;
    with k T = 0.25 it must certify, at a gamma no lower than the unheld loop's (monotone in T)."""
    p = _scalar_plant(lower=0.0, upper=0.01, a_rho=0.0)
    T = 0.1
    hot = _static_gain(p, 25.0)
    assert hold_analysis(p, hot, 0.0).holds  # the continuous-time loop is certified ...
    assert _refused(p, hot, T)  # ... its sampled version is unstable: refused
    mild = _static_gain(p, 2.5)
    a0, a1 = hold_analysis(p, mild, 0.0), hold_analysis(p, mild, T)
    assert a0.holds and a1.holds
    assert a1.gamma >= a0.gamma * (1 - 1e-3)
    # a second computation of the unheld case: the Q = 0 analysis LMI of lpvctrl.lmi.analysis
    # (its own functional, not lifted): the lifted form with a constant multiplier is no better
    ref = lpvctrl.lmi.analysis.analyze_controller(p, mild, region="box", delay_rate="any")
    assert a0.gamma >= ref.gamma * (1 - 0.03)


def test_plant_side_mismatch_is_covered_and_refused_beyond():
    """x_i' = (rho + delta_i) x_i + u_i with u = -2 x: stable iff rho + delta < 2. On rho in
    [0, 0.5] a mismatch bound 1.0 is certified; 2.0 lets an agent reach rho_i = 2.5: refused."""
    p = _scalar_plant(lower=0.0, upper=0.5, a_rho=1.0)
    c = _static_gain(p, 2.0)
    a = hold_analysis(p, c, 0.01, mismatch=[1.0])
    assert a.holds
    assert hold_analysis(p, c, 0.01).gamma <= a.gamma * (1 + 1e-3)
    assert _refused(p, c, 0.01, mismatch=[2.0])


@pytest.mark.slow  # a synthesis and two certificates: 7-16 s here
def test_unheld_design_refused_where_the_hold_matters():
    """The unicycle's slot-frame controller without servo states, synthesised without the hold
    (its gains reach 700), is refused by the hold certificate at T_c = 60 ms; at the simulator's
    10 ms it is certified, at a gamma above its unheld one, and the coverage records the hold."""
    p = _slot_plant_without_servos()
    nominal = lpvctrl.synthesize(p, "vertex", delay_rate="any", certify_result=False).controller
    cert = hold_certificate(p, nominal, 0.06)
    assert not cert.passed and cert.gamma_certified is None
    # with 10 ms (the simulator's period) the same controller is certified, at more than its unheld gamma
    ok = hold_certificate(p, nominal, 0.01)
    assert ok.passed and ok.coverage.hold == 0.01
    assert ok.gamma_certified > nominal.gamma
    assert any("hold: u held over T_c = 0.01 s" in line for line in ok.coverage.lines())


def test_synthesize_hold_options_are_checked_before_any_solve():
    p = lpvctrl.load_plant("unicycle_physical")
    with pytest.raises(ValueError, match="hold: expected a control period > 0"):
        lpvctrl.synthesize(p, delay_rate="any", hold=-1.0)
    with pytest.raises(ValueError, match="needs delay_rate 'any'"):
        lpvctrl.synthesize(p, hold=0.01)
    with pytest.raises(ValueError, match="controller_rho 'common'"):
        lpvctrl.synthesize(p, delay_rate="any", hold=0.01, mismatch=[0.1])




def test_a_slower_actuator_than_the_plant_file_says_leaves_the_envelope():
    """The unicycle's physical plant models its velocity servos as a 10 ms lag (the rig's
    mass / kv). The same rig with its servo gains halved (20 ms) leaves the envelope at once
    (actuator_time_constant), and its hand velocity departs further from the lagged model."""
    from sim.closedloop import simulate
    from sim.exchange import default_exchange
    from sim.robots import get

    p = lpvctrl.load_plant("unicycle_physical")
    c = zero_controller(p)
    runs = {}
    for slow in (1.0, 2.0):
        agents = get("unicycle").scenario(3, p, push_start=0.2)
        assert agents.lag == pytest.approx(0.01)
        m = agents.model
        m.actuator_gainprm[:, 0] /= slow
        m.actuator_biasprm[:, 2] /= slow
        assert agents.actuator_time_constant() == pytest.approx(0.01 * slow)
        runs[slow] = simulate(agents, c, p, 0.6, exchange=default_exchange(0))
    q = {k: tr.envelope["quantities"]["actuator_time_constant"] for k, tr in runs.items()}
    assert q[1.0]["inside"] and q[1.0]["max"] == pytest.approx(0.01)
    assert not q[2.0]["inside"] and "actuator_time_constant" in runs[2.0].envelope["left"]
    err = {k: tr.not_covered["hand_velocity_model_error"]["largest_error_m_s"] for k, tr in runs.items()}
    assert err[2.0] > 2 * err[1.0]
    assert "yaw_servo_lag" not in runs[1.0].not_covered  # the plant models the servos


def test_diffdrive_physical_scenario_watches_its_motors():
    """The diffdrive's physical plant models its wheel servos (15 ms, the rig's J_eff / kv =
    14.8 ms, inside); the envelope watches the torque the servos demand against their limit:
    the same rig with a 50 times lower torque limit (0.008 N m, below the 0.011 N m the servos
    hold in the orbit's steady turn against the centripetal force's moment about the centre of
    mass) leaves it (actuator_demand)."""
    from sim.closedloop import simulate
    from sim.exchange import default_exchange
    from sim.robots import get

    r = get("diffdrive")
    p = lpvctrl.load_plant(r.physical_plant)
    assert p.name == r.physical_plant and p.n == 4
    c = zero_controller(p)
    out = {}
    for scale in (1.0, 0.02):
        agents = r.scenario(3, p)
        assert agents.frame == "slot" and agents.lag == pytest.approx(0.015)
        agents.iface.torque_limit *= scale
        out[scale] = simulate(agents, c, p, 0.5, exchange=default_exchange(0)).envelope
    q = out[1.0]["quantities"]
    assert q["actuator_time_constant"]["inside"] and q["actuator_time_constant"]["max"] == pytest.approx(0.0148, abs=1e-4)
    assert q["actuator_demand"]["inside"]
    assert "actuator_demand" in out[0.02]["left"]


def test_a_robot_whose_actuators_are_not_modelled_is_not_called_certified(monkeypatch):
    """A robot whose plant and rig have no actuator dynamics (the VTOL before its rotor lag,
    ``actuators_modelled = False``): its certified physical runs are labelled 'certified except
    its actuators', so the demo's rule for certified runs (no actuator under not_covered) is not
    claimed for them; the unicycle's servos and the VTOL's rotors are modelled: 'certified'."""
    from types import SimpleNamespace

    from sim.closedloop import CERTIFIED_EXCEPT_ACTUATORS, run_label
    from sim.robots import get

    passed = SimpleNamespace(info={"certificate": {"passed": True}})
    assert run_label("vtol", passed, SimpleNamespace(name="vtol_physical")) == "certified"
    monkeypatch.setattr(type(get("vtol")), "actuators_modelled", False)
    assert run_label("vtol", passed, SimpleNamespace(name="vtol_physical")) == CERTIFIED_EXCEPT_ACTUATORS
    monkeypatch.undo()
    assert run_label("unicycle", passed, SimpleNamespace(name="unicycle_physical")) == "certified"
    failed = SimpleNamespace(info={"certificate": {"passed": False}})
    assert run_label("unicycle", failed, SimpleNamespace(name="unicycle_physical")).startswith("first round")
    assert run_label("vtol", passed, SimpleNamespace(name="vtol")).startswith("first round")  # the paper's plant


def test_hold_analysis_falls_back_to_sdpa_where_clarabel_stops(monkeypatch):
    """Clarabel stopping without an answer (NumericalError: the held loop of the one-state plant of
    tests/data/toy_scalar.toml at T_c = 0.05 s does) is not the end: SDPA solves the same LMIs, and
    its answer is re-checked like Clarabel's. Forced here, on a plant Clarabel solves: both solvers
    find one optimum (a second computation), and with both failing the error names both."""
    from lpvctrl.lmi import lmisolve
    from lpvctrl.lmi.solvers import available_solvers

    if "SDPA" not in available_solvers():
        pytest.skip("needs SDPA (sdpa-python)")
    p = _scalar_plant(lower=0.0, upper=0.5, a_rho=1.0)
    c = _static_gain(p, 2.0)
    ref = hold_analysis(p, c, 0.01)
    assert ref.holds and "Solved" in ref.status

    def clarabel_stops(self, *a, **k):
        raise SolverFailed("hold certificate: Clarabel stopped with status NumericalError", status="NumericalError")

    monkeypatch.setattr(lmisolve.LMIProblem, "_solve", clarabel_stops)
    monkeypatch.setenv("LPVCTRL_WITNESS", "0")  # (not answered from the store: solved again)
    got = hold_analysis(p, c, 0.01)
    assert got.holds and "optimal" in got.status
    assert got.gamma == pytest.approx(ref.gamma, rel=1e-3)

    def sdpa_stops(self, *a, **k):
        raise SolverFailed("SDPA stopped", status="crashed")

    monkeypatch.setattr(lmisolve.LMIProblem, "solve_sdpa", sdpa_stops)
    with pytest.raises(SolverFailed, match=r"Clarabel stopped with status NumericalError; then SDPA stopped"):
        hold_analysis(p, c, 0.01)

    def clarabel_refuses(self, *a, **k):
        raise Infeasible("hold certificate: Clarabel reports PrimalInfeasible", status="PrimalInfeasible")

    monkeypatch.setattr(lmisolve.LMIProblem, "_solve", clarabel_refuses)  # a proof of infeasibility is final
    with pytest.raises(Infeasible, match="PrimalInfeasible"):
        hold_analysis(p, c, 0.01)
