"""The analysis LMI (MATH §3.3) against closed forms and published values."""

import numpy as np
import pytest

import lpvctrl
from lpvctrl.lmi.analysis import analyze, analyze_controller, max_delay
from lpvctrl.model.modal import open_loop_delay_system


def test_scalar_delay_margin_is_sqrt2():
    """For x' = -x(t - tau) this Jensen LKF certifies exactly tau < sqrt(2) (true margin pi/2).

    Closed form: with A1 = 0, A2 = -1, the Schur complement of Theta is feasible iff tau^2 < 2.
    """
    tau = max_delay([[0.0]], [[-1.0]], hi=3.0, tol=1e-4)
    assert tau == pytest.approx(np.sqrt(2), abs=2e-4)
    assert tau < np.pi / 2


def test_classic_two_state_example_jensen_bound():
    """x' = [[-2, 0], [0, -0.9]] x + [[-1, 0], [-1, -1]] x(t - tau): the Jensen-based LKF is known
    to certify tau = 4.47 (true margin 6.17), the value reported in the delay literature."""
    tau = max_delay([[-2.0, 0.0], [0.0, -0.9]], [[-1.0, 0.0], [-1.0, -1.0]], hi=8.0, tol=1e-3)
    assert tau == pytest.approx(4.47, abs=0.01)


def test_a_delay_independent_system_is_certified_to_the_end_of_the_search(capsys):
    """x' = -x + 0.5 x(t - tau) is stable for every delay (-1 < -|0.5|, the scalar delay-independent
    condition): the margin is the search's end itself, and the command says so instead of a value
    just below it."""
    from lpvctrl.app.cli import main

    assert max_delay([[-1.0]], [[0.5]], hi=5.0, tol=1e-3) == 5.0
    assert main(["delay-margin", "--A", "[[-1]]", "--Ad", "[[0.5]]", "--hi", "5"]) == 0
    assert "every delay up to tau = 5 (--hi, the end of the search) is certified" in capsys.readouterr().out


def test_lti_performance_matches_hinf_norm_without_delay():
    """With no delay (tau_bar = 0) the LMI reduces to the bounded-real lemma: gamma -> ||G||_inf.
    G(s) = 1/(s + 1) has ||G||_inf = 1."""
    cl = open_loop_delay_system([[-1.0]], [[0.0]], B=[[1.0]], C=[[1.0]])
    res = analyze(lambda rho, lam: cl, np.zeros((1, 0)), np.zeros((1, 0)), (0.0,), 0.0)
    assert res.gamma == pytest.approx(1.0, abs=1e-3)


# the VTOL's 11-point grid is one Clarabel solve of 17-24 s: under slow. The default suite checks
# the published VTOL gains' 10.50 on the whole box (Theta_het, a condition at least as strong as the
# grid's: tests/test_analysis_options.py::test_reduced_form_falls_back_to_theta_het_on_the_published_vtol_gains)
@pytest.mark.parametrize("name,published_gamma", [("unicycle", 0.731),
                                                  pytest.param("vtol", 10.50, marks=pytest.mark.slow)])
def test_published_gains_certified_gamma(name, published_gamma):
    """MATH §5.3: the analysis LMI on the published gains gives 0.731 (unicycle) and 10.50 (VTOL)."""
    p = lpvctrl.load_plant(name)
    c = lpvctrl.published_controller(name)
    pts = p.box.grid(5) if name == "unicycle" else p.box.grid(11)
    if name == "unicycle":  # MATH's grid: rho1 in 5 points x rho2 in {0, 1}
        pts = p.box.grid((5, 2))
    # the VTOL's large gains defeat the reduced form (test_analysis_options.py tests that fallback on
    # them): Theta_het directly, the same condition, without the ~25 s of CPU of the failed attempt
    res = analyze_controller(p, c, pts, form="schur" if name == "vtol" else "reduced")
    assert res.gamma == pytest.approx(published_gamma, rel=0.01)
