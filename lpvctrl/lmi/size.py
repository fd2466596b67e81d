"""Size estimates for the LMI problems, checked before anything is built.

The builders evaluate every LMI on a dense basis of the decision variables ((size + 1) x size
float64, :meth:`lpvctrl.lmi.affine.VarLayout.basis`) and keep each LMI's coefficients as a sparse
matrix that cvxpy then compiles. The estimate is the dense basis plus, per LMI, about 2 m
non-zeros per variable (m the LMI's size) at 12 bytes each, three times over for cvxpy's copies.
An n = 200 plant asked numpy for 1.99 TiB before this check; now it is refused at once with the
estimate. The limit is $LPVCTRL_MAX_MEMORY_GB (default 8) gigabytes.
"""

from __future__ import annotations

import os

__all__ = ["DEFAULT_MAX_MEMORY_GB", "positive_env", "memory_limit_bytes", "lmi_bytes", "check_size", "check_synthesis_size",
           "check_analysis_size"]

DEFAULT_MAX_MEMORY_GB = 8.0


def positive_env(name: str, default: float, unit: str) -> float:
    """The positive number in environment variable ``name`` (``default`` when unset); anything
    else is an error naming the variable, the unit expected and what was given."""
    raw = os.environ.get(name)
    if raw is None:
        return default
    try:
        value = float(raw)
    except ValueError:
        value = float("nan")
    if not value > 0:
        raise ValueError(f"${name}: expected a positive number of {unit}, got {raw!r}")
    return value


def memory_limit_bytes() -> float:
    return positive_env("LPVCTRL_MAX_MEMORY_GB", DEFAULT_MAX_MEMORY_GB, "gigabytes") * 1e9


def lmi_bytes(n_vars: int, n_lmis: int, lmi_size: int) -> float:
    """Estimated peak bytes to build and compile ``n_lmis`` LMIs of size ``lmi_size`` in ``n_vars`` variables."""
    basis = 8.0 * (n_vars + 1) * n_vars
    coeffs = 3 * 12.0 * n_lmis * n_vars * 2 * lmi_size
    return basis + coeffs


def check_size(what: str, n_vars: int, n_lmis: int, lmi_size: int) -> float:
    """Raise ValueError (naming the estimate and how to raise the limit) above the memory limit."""
    est = lmi_bytes(n_vars, n_lmis, lmi_size)
    limit = memory_limit_bytes()
    if est > limit:
        raise ValueError(
            f"{what}: {n_lmis} LMIs of size {lmi_size} in {n_vars} decision variables would need about "
            f"{est / 1e9:.3g} GB, above the limit of {limit / 1e9:.3g} GB; use a smaller plant or grid, or raise "
            f"the limit with LPVCTRL_MAX_MEMORY_GB=...")
    return est


def _sym(k: int) -> int:
    return k * (k + 1) // 2


def check_synthesis_size(plant, n_points: int, n_vars: int | None = None) -> float:
    """The synthesis LMIs of MATH §4.3 on ``n_points`` parameter points; ``n_vars``: the decision
    variables of the layout (default: the count of :func:`lpvctrl.lmi.synthesis.synthesis_layout`
    without the extra delay-rate variables)."""
    n, nu, ny, s = plant.n, plant.nu, plant.ny, plant.s
    if n_vars is None:
        n_vars = 2 * _sym(n) + (s + 3) * _sym(2 * n) + (s + 1) * (2 * n * n + n * ny) + 2 * nu * n + nu * ny + 1
    n_lmis = n_points * 2 ** s * len(set(plant.lam_range)) + 2 ** s + 2
    return check_size(f"synthesis for plant {plant.name!r}", n_vars, n_lmis, 8 * n + plant.nw + plant.nz)


def check_analysis_size(n_vars: int, n_lmis: int, d: int, nw: int, nz: int, lmi_size: int | None = None) -> float:
    """The analysis LMI of MATH §3.3 for a closed loop of order d (LMIs of size about 3 d + nw + nz,
    or ``lmi_size``: 6 d + nw + nz for the Wirtinger functional)."""
    return check_size("analysis LMI", n_vars, n_lmis, 3 * d + nw + nz if lmi_size is None else lmi_size)
