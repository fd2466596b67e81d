"""Plant validation: every bad input of issue 2 item 3 gets its own clear error."""

import copy
import tomllib

import numpy as np
import pytest

import lpvctrl
from lpvctrl import AssumptionError, plant_from_dict
from lpvctrl.model.plantfile import example_path


def raw(name="unicycle"):
    return tomllib.loads(example_path(name).read_text())


def build(mutate, name="unicycle"):
    d = copy.deepcopy(raw(name))
    mutate(d)
    return plant_from_dict(d)


def test_examples_load_with_paper_dimensions(unicycle, vtol):
    assert (unicycle.n, unicycle.nw, unicycle.nu, unicycle.nz, unicycle.ny, unicycle.s) == (2, 2, 2, 2, 2, 2)
    assert (vtol.n, vtol.nw, vtol.nu, vtol.nz, vtol.ny, vtol.s) == (4, 5, 2, 6, 1, 1)
    # a32 = 0.0670 + 0.4390 rho, a34 = 0.0479 + 2.3440 rho, b21 = 0.9263 + 4.0760 rho (MATH §6.3)
    A = vtol.part("A_a1", [0.5])
    assert A[2, 1] == pytest.approx(0.0670 + 0.4390 * 0.5) and A[2, 3] == pytest.approx(0.0479 + 2.3440 * 0.5)
    assert vtol.part("B_a2", [0.5])[1, 0] == pytest.approx(0.9263 + 4.0760 * 0.5)
    assert unicycle.delay.tau([0.0, 1.0]) == pytest.approx(0.09)
    assert vtol.delay.tau([1.0]) == pytest.approx(0.45)


def test_modal_and_network_agree(vtol):
    rho = [0.3]
    P = vtol.patterns.matrices[1]
    net = vtol.network(rho, P)
    lam = vtol.patterns.eigenvalues[1]
    U = vtol.patterns.U
    for key in ("A1", "B2", "C12"):
        p, q = vtol.modal(rho, 0.0)[key].shape
        T = np.kron(U, np.eye(p)).T @ net[key] @ np.kron(U, np.eye(q))
        for i, li in enumerate(lam):
            np.testing.assert_allclose(T[i * p:(i + 1) * p, i * q:(i + 1) * q], vtol.modal(rho, li)[key], atol=1e-12)


def test_wrong_shape_names_field():
    def m(d):
        d["matrices"]["B_a2"]["const"] = [[1.0, 0.0, 0.0], [0.0, 0.1, 0.0]]
    with pytest.raises(ValueError, match=r"matrices\.B_a2.*expected coefficient stack of shape \(3, 2, 2\).*got shape \(3, 2, 3\)"):
        build(m)


def test_nan_and_inf_rejected():
    def m(d):
        d["matrices"]["C_a11"]["const"] = [[float("nan"), 0.0], [0.0, 1.0]]
    with pytest.raises(ValueError, match=r"matrices\.C_a11: expected finite"):
        build(m)

    def m2(d):
        d["parameters"]["upper"] = [float("inf"), 1.0]
    with pytest.raises(ValueError, match=r"parameters\.upper: expected finite"):
        build(m2)


def test_empty_and_inverted_box():
    def empty(d):
        d["parameters"]["lower"] = [5.0, 0.0]
    with pytest.raises(ValueError, match=r"box for 'rho1' is empty.*lower = 5.0, upper = 5.0"):
        build(empty)

    def inverted(d):
        d["parameters"]["lower"], d["parameters"]["upper"] = [5.0, 0.0], [-5.0, 1.0]
    with pytest.raises(ValueError, match=r"box for 'rho1' is inverted"):
        build(inverted)


def test_negative_rate_bound():
    def m(d):
        d["parameters"]["rate"] = [5.0, -1.0]
    with pytest.raises(ValueError, match=r"parameters\.rate: expected a non-negative rate bound for 'rho2', got -1.0"):
        build(m)


def test_tau_outside_bounds():
    def above(d):
        d["delay"]["tau_bar"] = 0.05
    with pytest.raises(ValueError, match=r"0 <= tau\(rho\) <= tau_bar = 0.05.*got tau in \[0, 0.09\]"):
        build(above)

    def negative(d):
        d["delay"]["tau0"] = -0.01
    with pytest.raises(ValueError, match=r"got tau in \[-0.01"):
        build(negative)


def test_delay_rate_at_least_one():
    def m(d):
        d["delay"]["grad"] = [0.0, 0.09]
        d["parameters"]["rate"] = [5.0, 12.0]  # sup tau_dot = 0.09 * 12 = 1.08
    with pytest.raises(ValueError, match=r"sup \|tau_dot\| < 1 under the rate bounds, got 1.08"):
        build(m)


def test_nonsymmetric_pattern():
    def m(d):
        d["patterns"]["matrices"][0][0][1] = -0.4
    with pytest.raises(ValueError, match=r"matrix 0 is not symmetric"):
        build(m)


def test_noncommuting_family_reports_worst_commutator():
    P1 = lpvctrl.normalized_laplacian(np.array([[0, 1, 0, 0, 1], [1, 0, 1, 0, 0], [0, 1, 0, 1, 0], [0, 0, 1, 0, 1], [1, 0, 0, 1, 0]]))
    P2 = lpvctrl.normalized_laplacian(np.array([[0, 1, 1, 0, 0], [1, 0, 0, 0, 0], [1, 0, 0, 1, 0], [0, 0, 1, 0, 1], [0, 0, 0, 1, 0]]))
    worst = np.linalg.norm(P1 @ P2 - P2 @ P1)

    def m(d):
        d["patterns"]["matrices"] = [P1.tolist(), P2.tolist()]
    with pytest.raises(ValueError, match=rf"does not commute.*worst commutator norm.*= {worst:.3g}"):
        build(m)


def test_empty_family():
    def m(d):
        d["patterns"]["matrices"] = []
    with pytest.raises(ValueError, match=r"patterns.matrices: expected a non-empty family"):
        build(m)


@pytest.mark.parametrize("key,what", [
    ("B_b2", "Assumption 3.1"), ("C_b21", "Assumption 3.1"), ("D_b21", "Assumption 3.1"),
    ("A_b1", "S1"), ("A_a2", "S2"), ("C_a22", "S3"),
])
def test_assumption_and_structural_conditions(key, what):
    p = lpvctrl.load_plant("unicycle")
    shape = p.parts[key].shape[1:]
    d = copy.deepcopy(raw())
    d["matrices"][key] = {"const": (0.3 * np.ones(shape)).tolist()}
    bad = plant_from_dict(d)
    with pytest.raises(AssumptionError, match=rf"matrices\.{key}: .*{what}.*violated.*max \|entry\| = 0.3"):
        bad.check_synthesis_assumptions()


def test_pattern_eigenvalues_outside_design_range():
    def m(d):
        d["patterns"]["lambda_range"] = [0.0, 1.5]
    with pytest.raises(ValueError, match=r"lambda_range: the pattern eigenvalues \[0, 1.809.*\] must lie inside"):
        build(m)


def test_unknown_plant_and_bad_toml(tmp_path):
    with pytest.raises(ValueError, match="neither a known example"):
        lpvctrl.load_plant("quadrotor")
    f = tmp_path / "bad.toml"
    f.write_text("format = [unterminated")
    with pytest.raises(ValueError, match="not valid TOML"):
        lpvctrl.load_plant(f)


def test_user_plant_file_round_trip(tmp_path):
    """A user copies the example file, edits it, and loads it by path."""
    text = example_path("unicycle").read_text().replace('name = "unicycle"', 'name = "my_robot"')
    f = tmp_path / "my_robot.toml"
    f.write_text(text)
    p = lpvctrl.load_plant(str(f))
    assert p.name == "my_robot" and p.n == 2
