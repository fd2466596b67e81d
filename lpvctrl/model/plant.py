"""Decomposable LPV plants with a parameter-varying delay (MATH §1).

Every plant matrix is ``M^sigma(rho) = I_N (x) M_a(rho) + P^sigma (x) M_b(rho)`` with M_a, M_b
affine in the scheduling vector rho (s,):  ``M(rho) = M[0] + sum_j rho_j M[1 + j]``.
The per-agent data are stored as coefficient stacks of shape (s + 1, p, q).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Mapping

import numpy as np

from lpvctrl.model.patterns import PatternFamily
from lpvctrl.model.plantopts import DesignOptions

__all__ = ["ParameterBox", "Delay", "Plant", "PART_KEYS", "PLANT_MATRICES", "AssumptionError"]

#: The plant matrices of (1) and the signal dimensions (rows, cols) they map between.
PLANT_MATRICES: dict[str, tuple[str, str]] = {
    "A1": ("n", "n"), "A2": ("n", "n"), "B1": ("n", "nw"), "B2": ("n", "nu"),
    "C11": ("nz", "n"), "C12": ("nz", "n"), "D11": ("nz", "nw"), "D12": ("nz", "nu"),
    "C21": ("ny", "n"), "C22": ("ny", "n"), "D21": ("ny", "nw"),
}


def _part_key(mat: str, part: str) -> str:
    return f"{mat[0]}_{part}{mat[1:]}"


#: Keys of the decentralised (a) and interconnected (b) parts, e.g. "A_a1", "C_b12".
PART_KEYS: tuple[str, ...] = tuple(_part_key(m, p) for m in PLANT_MATRICES for p in "ab")


class AssumptionError(ValueError):
    """The plant violates an assumption the synthesis needs (Assumption 3.1, S1-S3)."""


def _finite_vector(name: str, value, s: int | None = None) -> np.ndarray:
    arr = np.atleast_1d(np.asarray(value, dtype=float))
    if arr.ndim != 1 or (s is not None and arr.shape != (s,)):
        want = f"({s},)" if s is not None else "a vector"
        raise ValueError(f"{name}: expected shape {want}, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: expected finite values, got {arr.tolist()}")
    arr = arr.copy()
    arr.setflags(write=False)
    return arr


#: the most points a parameter grid may have (ParameterBox.grid)
MAX_GRID_POINTS = 10**6


@dataclass(frozen=True)
class ParameterBox:
    """The compact box P of scheduling parameters and their rate bounds v.

    names: (s,) labels; lower, upper: (s,) with lower <= upper; rate: (s,) with |d rho_j/dt| <= rate_j;
    rate_j = inf means no rate bound (certified by a P independent of rho_j, MATH §9.2).
    """

    names: tuple[str, ...]
    lower: np.ndarray
    upper: np.ndarray
    rate: np.ndarray

    def __post_init__(self) -> None:
        names = tuple(self.names)
        s = len(names)
        if s == 0:
            raise ValueError("parameters.names: expected at least one scheduling parameter, got none")
        if len(set(names)) != s:
            raise ValueError(f"parameters.names: expected distinct names, got {list(names)}")
        lo = _finite_vector("parameters.lower", self.lower, s)
        hi = _finite_vector("parameters.upper", self.upper, s)
        rate = np.atleast_1d(np.asarray(self.rate, dtype=float))  # inf allowed: no rate bound (MATH §9.2)
        if rate.shape != (s,) or np.any(np.isnan(rate)):
            raise ValueError(f"parameters.rate: expected {s} non-negative bounds (inf allowed), got {rate.tolist()}")
        rate = rate.copy()
        rate.setflags(write=False)
        for j in range(s):
            if not lo[j] < hi[j]:
                kind = "empty" if lo[j] == hi[j] else "inverted"
                raise ValueError(
                    f"parameters: the box for {names[j]!r} is {kind}: expected lower < upper, "
                    f"got lower = {lo[j]}, upper = {hi[j]}"
                )
            if rate[j] < 0:
                raise ValueError(
                    f"parameters.rate: expected a non-negative rate bound for {names[j]!r}, got {rate[j]}"
                )
        object.__setattr__(self, "names", names)
        object.__setattr__(self, "lower", lo)
        object.__setattr__(self, "upper", hi)
        object.__setattr__(self, "rate", rate)

    @property
    def s(self) -> int:
        return len(self.names)

    def vertices(self) -> np.ndarray:
        """The 2^s corners of the box, shape (2^s, s)."""
        return np.array(list(itertools.product(*zip(self.lower, self.upper))), dtype=float)

    @property
    def bounded(self) -> np.ndarray:
        """(s,) bool: which parameters have a finite rate bound."""
        return np.isfinite(self.rate)

    def rate_vertices(self) -> np.ndarray:
        """All sign patterns of the finite rate bounds, shape (2^s_bounded, s) (rows of +-v_j; 0 in the
        columns of parameters with rate = inf, whose rate enters no LMI: P and tau do not depend on them)."""
        return np.array(list(itertools.product(*[(-v, v) if np.isfinite(v) else (0.0,) for v in self.rate])),
                        dtype=float)

    def grid(self, k: int | tuple[int, ...]) -> np.ndarray:
        """A tensor grid with k points per axis (endpoints included), shape (prod k, s)."""
        ks = (k,) * self.s if np.isscalar(k) else tuple(k)
        if len(ks) != self.s or any(int(q) < 2 for q in ks):
            raise ValueError(f"grid: expected >= 2 points on each of {self.s} axes, got {ks}")
        count = int(np.prod([int(q) for q in ks], dtype=object))
        if count > MAX_GRID_POINTS:  # before anything is allocated (a list of tuples of this size)
            raise ValueError(f"grid: {' x '.join(str(int(q)) for q in ks)} = {count} points, more than the limit of "
                             f"{MAX_GRID_POINTS}; expected fewer points per axis")
        axes = [np.linspace(lo, hi, int(q)) for lo, hi, q in zip(self.lower, self.upper, ks)]
        return np.array(list(itertools.product(*axes)), dtype=float)

    def contains(self, rho, tol: float = 1e-9) -> bool:
        r = np.asarray(rho, dtype=float)
        return bool(np.all(r >= self.lower - tol) and np.all(r <= self.upper + tol))


@dataclass(frozen=True)
class Delay:
    """Affine parameter-varying delay ``tau(rho) = tau0 + grad . rho`` with bound tau_bar.

    Validated against a box by :meth:`check` (0 <= tau <= tau_bar on the box, sup tau_dot < 1).
    """

    tau0: float
    grad: np.ndarray
    tau_bar: float

    def __post_init__(self) -> None:
        t0 = float(self.tau0)
        tb = float(self.tau_bar)
        if not np.isfinite(t0):
            raise ValueError(f"delay.tau0: expected a finite number, got {self.tau0}")
        if not np.isfinite(tb) or tb < 0:
            raise ValueError(f"delay.tau_bar: expected a finite bound >= 0, got {self.tau_bar}")
        object.__setattr__(self, "tau0", t0)
        object.__setattr__(self, "tau_bar", tb)
        object.__setattr__(self, "grad", _finite_vector("delay.grad", self.grad))

    def tau(self, rho) -> float | np.ndarray:
        """tau at rho: (s,) -> float, or (K, s) -> (K,)."""
        r = np.asarray(rho, dtype=float)
        return self.tau0 + r @ self.grad

    def tau_dot(self, rho_dot) -> float | np.ndarray:
        """d tau / dt for a rate rho_dot: (s,) or (K, s)."""
        return np.asarray(rho_dot, dtype=float) @ self.grad

    def check(self, box: ParameterBox) -> None:
        if self.grad.shape != (box.s,):
            raise ValueError(f"delay.grad: expected shape ({box.s},), got shape {self.grad.shape}")
        taus = self.tau(box.vertices())  # affine: extremes at the vertices
        if taus.min() < -1e-12 or taus.max() > self.tau_bar + 1e-12:
            raise ValueError(
                f"delay: expected 0 <= tau(rho) <= tau_bar = {self.tau_bar} on the whole box, "
                f"got tau in [{taus.min():.6g}, {taus.max():.6g}]"
            )
        dep = self.grad != 0
        sup_rate = float(np.abs(self.grad[dep]) @ box.rate[dep])
        if np.isfinite(sup_rate) and sup_rate >= 1:  # inf (tau depends on a rate = inf parameter): only
            # delay_rate = "any" (MATH §9.1) can certify it; the LMI builders raise otherwise
            raise ValueError(
                f"delay: expected sup |tau_dot| < 1 under the rate bounds, got {sup_rate:.6g}"
            )


@dataclass(frozen=True)
class Plant:
    """A validated decomposable LPV plant (MATH §1.1-§1.5).

    name: label; dims: mapping with n, nw, nu, nz, ny; box: ParameterBox; delay: Delay;
    patterns: PatternFamily (the family used in demos, e.g. the paper's P-matrices);
    lam_range: (lam_min, lam_max) the design eigenvalue interval, which must contain every
    eigenvalue of ``patterns`` (the paper designs for [0, 2], valid for any N);
    parts: mapping PART_KEYS -> coefficient stack (s + 1, p, q); missing keys are zero;
    schedule: the file's ``[schedule]`` (:class:`lpvctrl.model.plantopts.ScheduleSpec`) or None;
    design: the file's ``[design]`` (:class:`lpvctrl.model.plantopts.DesignOptions`) or None.
    """

    name: str
    dims: Mapping[str, int]
    box: ParameterBox
    delay: Delay
    patterns: PatternFamily
    parts: Mapping[str, np.ndarray]
    lam_range: tuple[float, float] = (0.0, 2.0)
    description: str = ""
    units: Mapping[str, str] = field(default_factory=dict)
    schedule: object = None  # lpvctrl.model.plantopts.ScheduleSpec from [schedule], or None (the default)
    design: object = None    # lpvctrl.model.plantopts.DesignOptions from [design], or None (the defaults)

    def __post_init__(self) -> None:
        dims = dict(self.dims)
        for k in ("n", "nw", "nu", "nz", "ny"):
            v = dims.get(k)
            if not isinstance(v, (int, np.integer)) or v < 1:
                raise ValueError(f"dimensions.{k}: expected a positive integer, got {v!r}")
        s = self.box.s
        self.delay.check(self.box)
        unknown = set(self.parts) - set(PART_KEYS)
        if unknown:
            raise ValueError(f"matrices: unknown keys {sorted(unknown)}; expected keys among {list(PART_KEYS)}")
        parts: dict[str, np.ndarray] = {}
        for mat, (r, c) in PLANT_MATRICES.items():
            for p in "ab":
                key = _part_key(mat, p)
                shape = (s + 1, dims[r], dims[c])
                if key in self.parts:
                    arr = np.asarray(self.parts[key], dtype=float)
                    if arr.shape != shape:
                        raise ValueError(
                            f"matrices.{key}: expected coefficient stack of shape {shape} "
                            f"((1 + s) x {r} x {c}), got shape {arr.shape}"
                        )
                    if not np.all(np.isfinite(arr)):
                        raise ValueError(f"matrices.{key}: expected finite entries, got NaN or inf")
                    arr = arr.copy()
                else:
                    arr = np.zeros(shape)
                arr.setflags(write=False)
                parts[key] = arr
        lo, hi = (float(v) for v in self.lam_range)
        if not (np.isfinite(lo) and np.isfinite(hi) and lo <= hi):
            raise ValueError(f"lambda_range: expected finite [lo, hi] with lo <= hi, got {self.lam_range}")
        if self.patterns.lam_min < lo - 1e-9 or self.patterns.lam_max > hi + 1e-9:
            raise ValueError(
                f"lambda_range: the pattern eigenvalues [{self.patterns.lam_min:.6g}, {self.patterns.lam_max:.6g}] "
                f"must lie inside the design range [{lo}, {hi}]"
            )
        object.__setattr__(self, "dims", MappingProxyType(dims))
        object.__setattr__(self, "parts", MappingProxyType(parts))
        object.__setattr__(self, "lam_range", (lo, hi))
        object.__setattr__(self, "units", MappingProxyType(dict(self.units)))
        if self.design is None:
            object.__setattr__(self, "design", DesignOptions())

    # dimensions --------------------------------------------------------------------------
    n = property(lambda self: int(self.dims["n"]))
    nw = property(lambda self: int(self.dims["nw"]))
    nu = property(lambda self: int(self.dims["nu"]))
    nz = property(lambda self: int(self.dims["nz"]))
    ny = property(lambda self: int(self.dims["ny"]))
    s = property(lambda self: self.box.s)
    params = property(lambda self: self.box.names)

    # evaluation --------------------------------------------------------------------------
    def _rho(self, rho) -> np.ndarray:
        r = np.asarray(rho, dtype=float).reshape(-1)
        if r.shape != (self.s,):
            raise ValueError(f"rho: expected shape ({self.s},) for parameters {list(self.params)}, got {np.shape(rho)}")
        return r

    def part(self, key: str, rho) -> np.ndarray:
        """One part evaluated at rho (s,): e.g. ``part("A_a1", rho)`` -> (n, n)."""
        if key not in self.parts:
            raise KeyError(f"unknown plant part {key!r}; expected one of {list(PART_KEYS)}")
        c = self.parts[key]
        r = self._rho(rho)
        # np.tensordot(r, c[1:], axes=1)'s product, without its Python bookkeeping (this runs per step)
        return c[0] + np.dot(r.reshape(1, -1), c[1:].reshape(r.size, -1)).reshape(c.shape[1:])

    def is_constant(self, key: str) -> bool:
        return not np.any(self.parts[key][1:])

    def is_zero(self, key: str) -> bool:
        return not np.any(self.parts[key])

    def modal(self, rho, lam: float) -> dict[str, np.ndarray]:
        """Modal plant for eigenvalue lam (Theorem 2.1): each matrix ``M_a(rho) + lam M_b(rho)``."""
        r = self._rho(rho)
        return {m: self.part(_part_key(m, "a"), r) + lam * self.part(_part_key(m, "b"), r) for m in PLANT_MATRICES}

    def network(self, rho, P: np.ndarray) -> dict[str, np.ndarray]:
        """Network matrices ``I_N (x) M_a + P (x) M_b`` for a pattern P (N, N): (N p, N q) each."""
        r = self._rho(rho)
        P = np.asarray(P, dtype=float)
        eye = np.eye(P.shape[0])
        return {
            m: np.kron(eye, self.part(_part_key(m, "a"), r)) + np.kron(P, self.part(_part_key(m, "b"), r))
            for m in PLANT_MATRICES
        }

    # assumptions -------------------------------------------------------------------------
    def check_synthesis_assumptions(self) -> None:
        """Assumption 3.1 and the structural conditions S1-S3 (MATH §1.5); raises AssumptionError."""
        local_y = ("measure each agent's own state locally (C_a21) and let the neighbour information travel "
                   "through the controllers' exchange (their delayed neighbour terms Mb, Cb); a relative, delayed "
                   "measurement of the neighbours (the usual consensus set-up) is not in this class: put the "
                   "disagreement in the performance output instead (C_b12), docs/plant-file.md")
        rules = [
            ("B_b2", "Assumption 3.1 (B_b2 = 0)", "an agent's input may act only on itself: move the coupling "
             "into the dynamics (A_b2, delayed) or leave it to the controllers' exchange"),
            ("C_b21", "Assumption 3.1 (C_b21 = 0)", local_y),
            ("C_b22", "Assumption 3.1 (C_b22 = 0)", local_y),
            ("D_b12", "Assumption 3.1 (D_b12 = 0)", "weigh each agent's own input in z (D_a12)"),
            ("D_b21", "Assumption 3.1 (D_b21 = 0)", "let each measurement see only its own agent's disturbance (D_a21)"),
            ("A_b1", "structural condition S1 (A_b1 = 0)", "an instantaneous coupling of the agents is not "
             "supported by the synthesis (MATH 1.5): couple them through the delayed state (A_b2)"),
            ("A_a2", "structural condition S2 (A_a2 = 0)", "an agent's own delayed state is not supported by the "
             "synthesis (MATH 1.5): keep its own dynamics in A_a1 and only the neighbours' in A_b2"),
            ("C_a22", "structural condition S3 (C_a22 = 0)", "an agent's own delayed measurement is not supported "
             "(MATH 1.5): measure without delay (C_a21)"),
        ]
        for key, what, todo in rules:
            if not self.is_zero(key):
                biggest = float(np.max(np.abs(self.parts[key])))
                raise AssumptionError(
                    f"matrices.{key}: {what} is violated: expected all zero, got max |entry| = {biggest:.6g}; "
                    f"{todo}"
                )

    def __repr__(self) -> str:  # compact: the arrays are long
        return (
            f"Plant({self.name!r}, n={self.n}, nw={self.nw}, nu={self.nu}, nz={self.nz}, ny={self.ny}, "
            f"params={list(self.params)}, tau_bar={self.delay.tau_bar}, N={self.patterns.N}, m={self.patterns.m})"
        )
