"""The model-error channel of the held-loop certificate (issue 19, item 4): a norm-bounded error
|p_i| <= eps |q_i| per agent, against the small-gain closed form of a scalar loop, and its
declaration in a plant file's [design] table."""

import numpy as np
import pytest

from lpvctrl.certify import hold_certificate
from lpvctrl.lmi.hold import hold_analysis
from lpvctrl.lmi.solvers import Infeasible, SolverFailed
from lpvctrl.model.plantfile import plant_from_dict
from lpvctrl.model.plantopts import ModelError

from test_covered import RING5, _scalar_plant, _static_gain

K = 2.0
RHO_HI = 0.001  # the box is rho in [0, RHO_HI]: the worst rho is its top


def _loop():
    """x_i' = rho x_i + u_i + w_i (+ p_i), u_i = -K x_i, z_i = (x_i, 0.1 u_i)."""
    p = _scalar_plant(lower=0.0, upper=RHO_HI, a_rho=1.0)
    return p, _static_gain(p, K)


def _closed_form(eps, on):
    """Small gain, exact for a first-order loop: with a = K - rho > 0 and |p| <= e |x| (e = eps
    |(1, -K)| on the state, eps K on the input) the loop is stable for every time-varying error iff
    e < a, and its L2 gain w -> z is |(1, 0.1 K)| / (a - e) (reached by the constant error p = e x)."""
    a = K - RHO_HI
    e = eps * (np.hypot(1.0, K) if on == "state" else K)
    return np.hypot(1.0, 0.1 * K) / (a - e) if e < a else np.inf


def _refused(p, c, **kw):
    try:
        return not hold_analysis(p, c, 0.0, **kw).holds
    except (Infeasible, SolverFailed):
        return True


@pytest.mark.parametrize("on, eps, beyond", [("state", 0.3, 1.0), ("input", 0.5, 1.05)])
def test_scalar_loop_small_gain_closed_form(on, eps, beyond):
    p, c = _loop()
    a = hold_analysis(p, c, 0.0, model_error={"size": eps, "on": on})
    assert a.holds
    # certified, at the closed form: the S-procedure with one scalar is exact for this loop
    assert a.gamma == pytest.approx(_closed_form(eps, on), rel=2e-3)
    assert a.gamma >= _closed_form(eps, on) * (1 - 1e-6)  # never below the true gain
    assert np.isinf(_closed_form(beyond, on)) and _refused(p, c, model_error={"size": beyond, "on": on})


def test_size_zero_is_the_certificate_without_the_channel():
    p, c = _loop()
    g0 = hold_analysis(p, c, 0.01).gamma
    assert hold_analysis(p, c, 0.01, model_error={"size": 0.0}).gamma == pytest.approx(g0, rel=1e-9)
    # and the channel is continuous at 0: a tiny error costs a tiny gamma
    g_small = hold_analysis(p, c, 0.01, model_error={"size": 1e-4}).gamma
    assert g0 * (1 - 1e-6) <= g_small <= g0 * (1 + 1e-3)


def test_rows_restrict_where_the_error_enters():
    """An error on no dynamics of x (rows given) can only enter where declared: on the state row
    of a one-state plant it is the whole state (the same closed form)."""
    p, c = _loop()
    a = hold_analysis(p, c, 0.0, model_error={"size": 0.3, "on": "state", "rows": [0]})
    assert a.gamma == pytest.approx(_closed_form(0.3, "state"), rel=2e-3)
    with pytest.raises(ValueError, match=r"model_error.rows: expected state indices < n = 1"):
        hold_analysis(p, c, 0.0, model_error={"size": 0.3, "rows": [1]})


def test_hold_certificate_records_the_size_and_how_it_was_obtained():
    p, c = _loop()
    how = "measured by sim.fidelity over the envelope"
    cert = hold_certificate(p, c, 0.01, model_error={"size": 0.3, "how": how})
    assert cert.passed
    assert cert.coverage.model_error == {"size": 0.3, "on": "state", "rows": None, "how": how, "region": None,
                                         "residual": 0.0}
    line = next(ln for ln in cert.coverage.lines() if ln.startswith("model error:"))
    assert "0.3" in line and how in line
    plain = hold_certificate(p, c, 0.01)
    assert plain.coverage.model_error is None
    assert "model error: none" in "\n".join(plain.coverage.lines())
    assert cert.gamma_certified > plain.gamma_certified


def _design_plant(design):
    return plant_from_dict({
        "format": "lpvctrl-plant/1", "name": "scalar_design", "description": "test",
        "dimensions": {"n": 1, "nw": 1, "nu": 1, "nz": 2, "ny": 1},
        "parameters": {"names": ["rho"], "lower": [0.0], "upper": [0.5], "rate": [0.1]},
        "delay": {"tau0": 0.0, "grad": [0.0], "tau_bar": 0.05},
        "patterns": {"lambda_range": [0.0, 2.0], "names": ["ring"], "matrices": [RING5]},
        "matrices": {"A_a1": {"const": [[0.0]], "rho": [[1.0]]}, "B_a1": {"const": [[1.0]]},
                     "B_a2": {"const": [[1.0]]}, "C_a11": {"const": [[1.0], [0.0]]},
                     "D_a12": {"const": [[0.0], [0.1]]}, "C_a21": {"const": [[1.0]]}},
        "design": design,
    })


def test_plant_file_declares_the_model_error():
    how = "measured by sim.fidelity over the envelope"
    p = _design_plant({"delay_rate": "any", "hold_period": 0.01, "model_error": {"size": 0.2, "how": how}})
    assert p.design.model_error == ModelError(0.2, "state", None, how)
    q = _design_plant({"delay_rate": "any", "hold_period": 0.01,
                       "model_error": {"size": 0.2, "region": {"speed": 3, "yaw_rate": 20.0}}})
    assert q.design.model_error.to_dict()["region"] == {"speed": 3.0, "yaw_rate": 20.0}
    assert p.design.certificate_options() == {"model_error": {"size": 0.2, "on": "state", "rows": None, "how": how,
                                                              "region": None, "residual": 0.0}}
    assert "model_error" not in p.design.synthesis_options()  # certified after the synthesis


@pytest.mark.parametrize("me, pattern", [
    ({"size": -1.0}, r"design\.model_error\.size: expected a finite number >= 0, got -1\.0"),
    ({"on": "state"}, r"design\.model_error\.size: missing"),
    ({"size": 0.1, "on": "output"}, r"design\.model_error\.on: expected 'state' or 'input', got 'output'"),
    ({"size": 0.1, "rows": [3]}, r"design\.model_error\.rows: expected state indices < n = 1, got \[3\]"),
    ({"size": 0.1, "rows": [0], "on": "input"}, r"design\.model_error\.rows: only with on = 'state'"),
    ({"size": 0.1, "sise": 1}, r"design\.model_error\.sise: unknown key"),
    ({"size": 0.1, "how": 3}, r"design\.model_error\.how: expected a string"),
    ({"size": 0.1, "region": {"speed": -1.0}}, r"design\.model_error\.region\.speed: expected a finite bound > 0"),
    ({"size": 0.1, "region": [1.0]}, r"design\.model_error\.region: expected a table of bounds"),
    (0.1, r"design\.model_error: expected a table"),
])
def test_bad_model_error_is_refused_naming_the_field(me, pattern):
    with pytest.raises(ValueError, match=pattern):
        _design_plant({"delay_rate": "any", "hold_period": 0.01, "model_error": me})


def test_model_error_needs_the_hold():
    with pytest.raises(ValueError, match=r"design\.model_error: only with design\.hold_period"):
        _design_plant({"delay_rate": "any", "model_error": {"size": 0.1}})


def test_a_certificate_with_the_channel_is_one_without_it():
    """Dropping the channel's rows and columns from W (a principal submatrix) leaves the LMI
    without it at the same values: so gamma without the channel is never above gamma with it (a
    second computation, by numpy, of what the solve says)."""
    from lpvctrl.lmi.hold import numeric_worst

    p = _scalar_plant(lower=0.0, upper=0.5, a_rho=1.0)
    c = _static_gain(p, K)
    a = hold_analysis(p, c, 0.01, model_error={"size": 0.2})
    assert a.holds
    n0 = 4 * 2 * p.n + p.nw
    v0 = dict(a.values, G=a.values["G"][:n0], dm=None)
    assert numeric_worst(p, v0, 0.01, []) < 0
    assert hold_analysis(p, c, 0.01).gamma <= a.gamma * (1 + 1e-6)
