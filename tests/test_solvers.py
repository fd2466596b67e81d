"""The solver gateway: cvxpy's status words as the gateway spells them, and no cvxpy import for
the commands that solve nothing."""

import subprocess
import sys

import cvxpy as cp

from lpvctrl.lmi import solvers


def test_status_words_are_cvxpys():
    assert solvers._ACCEPTED == {cp.OPTIMAL: False, cp.OPTIMAL_INACCURATE: True}
    assert solvers._INFEASIBLE == {cp.INFEASIBLE, cp.INFEASIBLE_INACCURATE, cp.UNBOUNDED, cp.UNBOUNDED_INACCURATE}
    assert solvers._USER_LIMIT == cp.USER_LIMIT


def test_the_gateway_and_the_cli_set_up_import_no_cvxpy():
    code = ("import sys, lpvctrl.lmi.solvers, lpvctrl.lmi.witness, lpvctrl.app.cli; "
            "print('cvxpy' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "False"
