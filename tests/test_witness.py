"""One problem, one solve: the witness store of the analysis LMIs (lpvctrl/lmi/witness.py, issue 17).

A stored witness answers the same problem again only after a full numpy re-check; a witness that
was edited, or belongs to another problem, is ignored and the problem solved."""

import numpy as np
import pytest

from lpvctrl.lmi import witness
from lpvctrl.lmi.analysis import analyze
from lpvctrl.model.modal import open_loop_delay_system


def _first_order(a: float, tau_bar: float = 0.0, **kw):
    """x' = -a x + w, z = x (tau_bar: a delayed copy -0.1 x(t - tau) too): gamma = 1/a without delay."""
    cl = open_loop_delay_system([[-a]], [[-0.1 if tau_bar else 0.0]], B=[[1.0]], C=[[1.0]])
    return analyze(lambda rho, lam: cl, np.zeros((1, 0)), np.zeros((1, 0)), (0.0,), tau_bar, **kw)


@pytest.fixture
def disk(tmp_path, monkeypatch):
    monkeypatch.setenv("LPVCTRL_CACHE_DIR", str(tmp_path))
    witness.clear_memory()
    yield tmp_path / "witness"
    witness.clear_memory()


def test_the_same_problem_is_answered_by_its_witness(disk):
    first = _first_order(2.0)
    assert first.report.solver != "witness" and first.gamma == pytest.approx(0.5, abs=1e-3)  # ||1/(s+2)||_inf
    again = _first_order(2.0)
    assert again.report.solver == "witness" and again.holds
    assert again.gamma == first.gamma and np.array_equal(again.x, first.x)
    # a later process: memory forgotten, the disk copy re-checked
    witness.clear_memory()
    later = _first_order(2.0)
    assert later.report.solver == "witness" and later.gamma == first.gamma
    # another problem of the same size is solved, not answered by that witness
    other = _first_order(4.0)
    assert other.report.solver != "witness" and other.gamma == pytest.approx(0.25, abs=1e-3)


def test_an_edited_witness_is_refused_and_the_problem_solved(disk):
    first = _first_order(2.0, tau_bar=0.5)
    (path,) = [p for p in disk.iterdir() if p.suffix == ".npz"]
    with np.load(path) as z:
        stored = {k: z[k] for k in z.files}
    bad = stored["x"].copy()
    bad[-1] = 0.5 * bad[-1]  # claim half the gamma: the LMI at that gamma fails its eigenvalue check
    with open(path, "wb") as fh:
        np.savez(fh, **dict(stored, x=bad))
    witness.clear_memory()
    again = _first_order(2.0, tau_bar=0.5)
    assert again.report.solver != "witness" and again.holds
    assert again.gamma == pytest.approx(first.gamma, rel=1e-4)
    for junk in (b"not a numpy file", np.zeros(3)):  # unreadable, or the wrong size: solved
        if isinstance(junk, bytes):
            path.write_bytes(junk)
        else:
            with open(path, "wb") as fh:
                np.savez(fh, **dict(stored, x=junk))
        witness.clear_memory()
        r = _first_order(2.0, tau_bar=0.5)
        assert r.report.solver != "witness" and r.gamma == pytest.approx(first.gamma, rel=1e-4)


def test_the_store_can_be_turned_off(disk, monkeypatch):
    _first_order(3.0)
    with witness.disabled():
        assert _first_order(3.0).report.solver != "witness"
    monkeypatch.setenv("LPVCTRL_WITNESS", "0")
    assert _first_order(3.0).report.solver != "witness"


def test_the_command_line_keeps_witnesses_in_the_cache(disk, capsys):
    """`lpvctrl delay-margin` twice: the second bisection re-checks the first one's witnesses
    (the same answer, 4.47 on the classic example) instead of solving again."""
    from lpvctrl.app.cli import main

    argv = ["delay-margin", "--A", "[[-2, 0], [0, -0.9]]", "--Ad", "[[-1, 0], [-1, -1]]", "--tol", "0.01"]
    assert main(argv) == 0
    first = capsys.readouterr().out
    stored = sorted(disk.glob("*.npz"))
    assert "tau = 4.46" in first and stored  # within --tol 0.01 below the 4.47 of tol 1e-3
    witness.clear_memory()
    assert main(argv) == 0
    assert capsys.readouterr().out == first
    assert sorted(disk.glob("*.npz")) == stored  # nothing new was solved


# --- direct LMI problems (lpvctrl.lmi.lmisolve.LMIProblem): the same store -------------------------------------
def _max_eig_problem(A):
    """minimise x subject to A - x I <= 0: x = the largest eigenvalue of A (a closed form)."""
    from scipy import sparse

    from lpvctrl.lmi.lmisolve import LMIProblem

    m = A.shape[0]
    lp = LMIProblem(1)
    lp.add_lmi(A, sparse.csr_matrix(-np.eye(m).reshape(1, -1)))
    return lp


def test_a_direct_lmi_problem_met_again_is_answered_by_its_witness(disk):
    A = np.array([[2.0, 1.0, 0.0], [1.0, 3.0, 0.5], [0.0, 0.5, -1.0]])
    x1, rep1 = _max_eig_problem(A).solve(np.ones(1))
    assert x1[0] == pytest.approx(np.linalg.eigvalsh(A)[-1], rel=1e-6)
    assert not rep1.from_witness and rep1.iterations > 0
    x2, rep2 = _max_eig_problem(A).solve(np.ones(1))
    assert rep2.from_witness and rep2.iterations == 0 and x2[0] == x1[0]
    # another problem (a different A) is solved, not answered by the first one's witness
    x3, rep3 = _max_eig_problem(A + np.eye(3)).solve(np.ones(1))
    assert not rep3.from_witness and x3[0] == pytest.approx(x1[0] + 1, rel=1e-6)


def test_a_direct_witness_that_fails_its_lmi_is_refused(disk):
    from lpvctrl.lmi import witness

    A = np.diag([1.0, 2.0])
    lp = _max_eig_problem(A)
    witness.store(lp.key(np.ones(1), {}), np.array([1.5]))  # below lambda_max = 2: A - 1.5 I is not <= 0
    x, rep = lp.solve(np.ones(1))
    assert not rep.from_witness and x[0] == pytest.approx(2.0, rel=1e-6)


def _no_solver(*a, **k):
    raise AssertionError("a solver ran")


@pytest.fixture
def fresh(monkeypatch):
    """A fresh clone's store: nothing in memory, no cache folder (only the shipped witnesses)."""
    monkeypatch.delenv("LPVCTRL_CACHE_DIR", raising=False)
    before = witness.use_folder(None)
    witness.clear_memory()
    yield
    witness.use_folder(before)
    witness.clear_memory()


def test_the_shipped_witnesses_answer_the_published_certificates(fresh, monkeypatch):
    # the paper's published VTOL gains, certified 10.50 on the whole box (MATH §5), with no solver:
    # every analysis LMI of the certificate is answered by a shipped witness, re-checked here
    # (fails when the code that builds those LMIs changes: python -m sim.certified witnesses)
    from lpvctrl.app.api import certify_controller
    from lpvctrl.lmi import analysis
    from lpvctrl.paper.published import published_controller

    monkeypatch.setattr(analysis, "solve", _no_solver)
    cert = certify_controller(published_controller("vtol"), "vtol")
    assert cert.passed and cert.gamma_certified == pytest.approx(10.50, abs=0.01)
    assert all(p.suffix in (".npz", ".failed") for p in witness.SHIPPED_FOLDER.iterdir())


def test_an_edited_shipped_witness_is_refused(fresh, monkeypatch, tmp_path):
    # the same files with x scaled: each fails its re-check, so the certificate goes to the solver
    from lpvctrl.app.api import certify_controller
    from lpvctrl.lmi import analysis
    from lpvctrl.paper.published import published_controller

    for f in witness.SHIPPED_FOLDER.glob("*.failed"):  # the markers kept: only the witnesses edited
        (tmp_path / f.name).touch()
    for f in witness.SHIPPED_FOLDER.glob("*.npz"):
        with np.load(f) as z:
            d = {k: z[k] for k in z.files}
        d["x"] = d["x"] * 1.5 + 1.0
        np.savez(tmp_path / f.name, **d)
    monkeypatch.setattr(witness, "SHIPPED_FOLDER", tmp_path)
    monkeypatch.setattr(analysis, "solve", _no_solver)
    with pytest.raises(AssertionError, match="a solver ran"):
        certify_controller(published_controller("vtol"), "vtol")
