"""The same performance problem posed centrally on the whole N-agent network (no decomposition).

Each topology sigma gives one plant of order N n whose interconnected parts are P^sigma (x) M_b
with the eigenvalue fixed at 1; one full-order centralised controller of order N n and one set
of LMI variables serve every topology. Used to check the decomposition (Theorem 2.1) and to
show what it saves (``bench/bench_synthesis.py``).
"""

from __future__ import annotations

import cvxpy as cp
import numpy as np

from lpvctrl.lmi.affine import lmi_coefficients, lmi_constraint
from lpvctrl.lmi.synthesis import _affine, lmi_matrix, synthesis_layout
from lpvctrl.model.patterns import PatternFamily
from lpvctrl.model.plant import Plant
from lpvctrl.lmi.solvers import DEFAULT_SOLVER, SolveReport, solve

__all__ = ["centralised_plant", "centralised_gamma"]


def centralised_plant(plant: Plant, P: np.ndarray) -> Plant:
    """The network plant for one pattern matrix P (N, N) as a single plant of order N n."""
    P = np.asarray(P, float)
    N = P.shape[0]
    parts = {}
    for key, c in plant.parts.items():
        M = P if key.split("_")[1][0] == "b" else np.eye(N)
        parts[key] = np.stack([np.kron(M, ci) for ci in c])
    return Plant(f"{plant.name}-central-{N}", {k: v * N for k, v in plant.dims.items()}, plant.box, plant.delay,
                 PatternFamily(np.ones((1, 1, 1))), parts, lam_range=(1.0, 1.0))


def centralised_gamma(plant: Plant, patterns: np.ndarray, *, solver: str = DEFAULT_SOLVER,
                      eps: float = 1e-6) -> tuple[float, SolveReport, int]:
    """Minimal gamma of the centralised synthesis (vertex mode) for a switching family
    patterns (m, N, N). Returns (gamma, solve report, number of decision variables)."""
    plants = [centralised_plant(plant, P) for P in np.asarray(patterns, float)]
    layout = synthesis_layout(plants[0])
    x = cp.Variable(layout.size)
    basis = layout.basis_chunks()
    cons = []
    for pl in plants:
        for rho in pl.box.vertices():
            for rd in pl.box.rate_vertices():
                f0, F = lmi_coefficients(lambda v: lmi_matrix(pl, v, rho, rd, 1.0), layout, basis)
                cons.append(lmi_constraint(x, f0, F, eps))
    for rho in plant.box.vertices():
        f0, F = lmi_coefficients(lambda v: -_affine(v["Pt"], rho), layout, basis)
        cons.append(lmi_constraint(x, f0, F, eps))
    for name in ("Qt", "Rt"):
        f0, F = lmi_coefficients(lambda v: -v[name], layout, basis)
        cons.append(lmi_constraint(x, f0, F, eps))
    gamma = x[layout.size - 1]
    prob = cp.Problem(cp.Minimize(gamma), cons + [gamma >= 0])
    rep = solve(prob, solver, label=f"centralised N = {patterns.shape[1]}")
    return float(gamma.value), rep, layout.size
