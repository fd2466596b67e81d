"""The synthesis pipeline's steps that need no solver: the mismatch line search on known functions."""

import math

import numpy as np
import pytest

from lpvctrl.lmi.solvers import Infeasible
from lpvctrl.synth.pipeline import mismatch_line_search


def test_line_search_finds_the_minimum_of_a_known_function():
    # gamma*(eps) = 1 + (log10 eps - 0.3)^2: the minimum is at eps = 10^0.3; the log grid's best point is
    # eps = 1, its bracket [0.1, 10] in eps, and 4 golden-section steps shrink it to 2 * 0.618^5 ~ 0.18 decades
    calls = []

    def gamma_of(e):
        calls.append(e)
        return 1.0 + (math.log10(e) - 0.3) ** 2

    eps = mismatch_line_search(gamma_of)
    assert len(calls) == 7 + 2 + 4  # the grid, the two golden points, one point a step
    assert abs(math.log10(eps) - 0.3) < 0.09
    tried = list(calls)
    assert eps in tried and gamma_of(eps) == min(gamma_of(e) for e in tried)  # the best point evaluated


def test_line_search_on_an_edge_of_the_grid_and_with_infeasible_points():
    # infeasible (inf) below eps = 1e2, decreasing above it: the best is the grid's last point, 1e3
    eps = mismatch_line_search(lambda e: np.inf if e < 1e2 else 1.0 / e)
    assert eps == pytest.approx(1e3)


def test_line_search_refuses_when_nothing_is_feasible():
    with pytest.raises(Infeasible, match="no eps in 1e-3..1e3"):
        mismatch_line_search(lambda e: np.inf)
