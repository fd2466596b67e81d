"""The N-agent networked closed loop (plant (1) + distributed controller (12)-(14)) as a DDE.

State of agent i: plant x_i (n,) and controller x_k,i (n,); stacked Z = [X | XK]: (N, 2n).
With the current topology P = P^sigma(t), rho = rho(t), tau = tau(rho(t)) and w = w(t) (N, nw):

    y  = X Ca21' + Xd Ca22' + W Da21' + P (X Cb21' + Xd Cb22' + W Db21')        (plant measurement)
    u  = XK Ca' + Da y + P (XKd Cb')                                             (controller output)
    x' = X Aa1' + Xd Aa2' + W Ba1' + u Ba2' + P (X Ab1' + Xd Ab2' + W Bb1' + u Bb2')
    xk'= XK Ma' + y Ba' + P (XKd Mb')
    z  = X Ca11' + Xd Ca12' + W Da11' + u Da12' + P (X Cb11' + ...)

where Xd = X(t - tau), XKd = XK(t - tau) (row-per-agent convention: ``X M'`` is M applied to
every agent). Agent i's controller reads only y_i, its own x_k,i, and x_k,j(t - tau) for the j
with P_ij != 0 (:meth:`Network.neighbours`); the neighbour exchange is a sparse product
(scipy.sparse CSR), so the cost per step is linear in N for sparse patterns.

The map [Z, Zd, W] -> [x', xk', u, y, z] is linear with coefficients polynomial (degree <= 3)
in rho (products of at most three affine factors). It is compiled once: fitted exactly on
polynomial coefficients and checked against direct evaluation, so each stage costs one small
tensordot plus a few (N, .) x (., .) products and one sparse product.

Delay profiles and per-agent scheduling (issues 9, 11; MATH §9.1, §9.3)
-----------------------------------------------------------------------
``simulate(delay=)`` takes any :class:`lpvctrl.netsim.signals.DelayProfile`: the plant's
tau(rho_bar(t)) (default), a constant, a user function (falsifiers), or a
:class:`~lpvctrl.netsim.signals.SampledExchange` (broadcast every h_s, transport delay,
whole-network packet loss with at most K losses in a row, jitter), whose delay is the age of the
newest delivered sample: Xd = X(t_k(t)), read from the history buffer at the send instant. One
common tau(t) for every link keeps the network decomposable. ``rho_offsets=`` runs agent i's
plant (and with ``controller_rho="own"`` its controller) on rho_bar(t) + delta_i(t); the
compiled map is then replaced by :meth:`Network.evaluate_agents`, a staged map (y, then
[u, xk'], then [x', z]) whose coefficients, affine in rho, are applied per agent with one
matrix product per stage ([V, rho_1 V, ..., rho_s V] @ S); neighbour sums are formed first and
multiplied by the receiver's coefficients. The delay uses rho_bar.

Integrator
----------
Classic fourth-order Runge-Kutta with a fixed step h. Delayed values come from one
:class:`lpvctrl.netsim.delaybuffer.DelayBuffer` of Z with cubic Hermite interpolation (the derivative
at each step point is pushed too; it is the next step's first stage, "first same as last"), so
the delayed values are O(h^4) accurate and the scheme keeps order 4 on smooth solutions
(measured in tests/test_netsim.py). sigma(t) is held over each step at its value at the step
start, so switch instants are rounded up to the step grid (exact when the switching period is
a multiple of h); the derivative pushed at a step's end uses the step's own topology (the
left limit), and the next step restarts from the new topology's derivative.

Delays shorter than the step (the unicycle's tau = 0.09 |cos 5t| reaches 0): a stage at time
t_s may need Z(t_s - tau) with t_s - tau later than the last accepted point t_n. Then the last
interval's Hermite cubic is continued past t_n (at most one step); for a smooth solution this
is O(h^4) accurate, the scheme stays explicit and linear, and at tau = 0 it reduces to the
undelayed RK4 with extrapolated coupling values (measured order ~4 with tau = 0.09 sin^2 t,
tests/test_netsim.py). Derivative jumps that fall between grid points (a kink of the initial
history at t0 carried forward by a time-varying delay, kinks of tau such as |cos 5t|) are not
tracked; each costs one locally lower-order step, as for any fixed-step DDE scheme without
discontinuity tracking. Steps are validated before anything runs:
``h <= tau_bar / 4`` (the history buffer resolves the delay) and ``h * r <= 2.5`` with r the
largest |eigenvalue| of the frozen closed loop at the box vertices (inside RK4's stability region).
"""

from __future__ import annotations

import io
import itertools
import json
import math
import zipfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import scipy.sparse as sp

from lpvctrl.model.patterns import circulant, circulant_eigenvalues
from lpvctrl.netsim.delaybuffer import DelayBuffer
from lpvctrl.netsim.signals import (
    DelayProfile, Disturbance, PlantDelay, RhoOffsets, SampledExchange, Schedule, Switching,
)

__all__ = [
    "Network", "SimResult", "DivergenceError", "simulate", "sparse_circulant", "circulant_family",
    "network_patterns", "load_run", "default_step", "check_step", "run", "run_to_file", "controller_for",
    "RESULT_FIELDS",
]

#: Arrays in a run file, time axis first.
RESULT_FIELDS = {
    "t": "(T,) time, s",
    "x": "(T, N, n) plant states",
    "xk": "(T, N, n) controller states",
    "u": "(T, N, nu) control inputs",
    "y": "(T, N, ny) measurements",
    "z": "(T, N, nz) performance outputs",
    "w": "(T, N, nw) disturbances",
    "sigma": "(T,) topology index (0-based into the pattern family)",
    "rho": "(T, N, s) scheduling parameters of each agent's plant (rho_bar + delta_i)",
    "rho_common": "(T, s) common scheduling rho_bar (drives the delay; the controllers' with controller_rho='common')",
    "tau": "(T,) delay, s",
}

_NICE_STEPS = (0.05, 0.02, 0.01, 0.005, 0.002, 0.001, 5e-4, 2e-4, 1e-4, 5e-5, 2e-5, 1e-5)


class DivergenceError(RuntimeError):
    """The run blew up; ``t`` is the time and ``agent`` the agent with the largest state."""

    def __init__(self, t: float, agent: int, value: float):
        self.t, self.agent, self.value = float(t), int(agent), float(value)
        super().__init__(f"simulation diverged at t = {t:.6g} s: agent {agent} has |state| = {value:.3g}; "
                         "nothing was written")


# ============================================================================ patterns
def sparse_circulant(N: int, sigma: int) -> sp.csr_array:
    """The sigma-neighbour ring matrix (45) as sparse CSR (N, N) (:func:`lpvctrl.model.patterns.circulant`)."""
    return circulant(N, sigma, sparse=True)


def circulant_family(N: int, m: int) -> tuple[list[sp.csr_array], np.ndarray]:
    """m ring topologies sigma = 1..m (capped at (N-1)//2, repeating the last) for N agents.

    Returns (patterns: list of m CSR (N, N), eigenvalues (m, N) in closed form). Circulants
    commute and are symmetric (Assumption 2.2), with spectra in [0, 2] for every N.
    """
    smax = max(1, (N - 1) // 2)
    sig = [min(k, smax) for k in range(1, m + 1)]
    return [sparse_circulant(N, s) for s in sig], np.stack([circulant_eigenvalues(N, s) for s in sig])


def network_patterns(plant, agents: int | None = None):
    """The topology family for a run: the plant's own family when ``agents`` is None or equals
    its N, else :func:`circulant_family` with as many topologies as the plant's family.
    Returns (patterns: list of m CSR (N, N), eigenvalues (m, N), description)."""
    fam = plant.patterns
    if agents is None or agents == fam.N:
        return ([sp.csr_array(P) for P in fam.matrices], np.asarray(fam.eigenvalues),
                f"plant family {list(fam.names)}")
    if isinstance(agents, bool) or not isinstance(agents, (int, np.integer)) or agents < 3:
        raise ValueError(f"agents: expected an integer >= 3 (or the plant's N = {fam.N}), given {agents!r}")
    pats, eig = circulant_family(int(agents), fam.m)
    return pats, eig, f"rings sigma = 1..{fam.m} (capped at (N-1)//2) for N = {agents}"


# ============================================================================ compiled loop
def _monomials(s: int, deg: int) -> list[tuple[int, ...]]:
    return [e for d in range(deg + 1) for e in itertools.product(range(d + 1), repeat=s) if sum(e) == d]


class _PolyMap:
    """Matrix-valued polynomial in rho fitted exactly from a function on sample points."""

    def __init__(self, fn: Callable[[np.ndarray], np.ndarray], lower, upper, deg: int = 3):
        lower, upper = np.asarray(lower, float), np.asarray(upper, float)
        s = lower.size
        self.exps = np.array(_monomials(s, deg))  # (M, s)
        self.center = 0.5 * (lower + upper)
        self.scale = np.where(upper > lower, 0.5 * (upper - lower), 1.0)
        M = len(self.exps)
        rng = np.random.default_rng(12345)
        pts = self.center + self.scale * rng.uniform(-1, 1, size=(3 * M + 4, s))
        vals = np.array([fn(p) for p in pts])  # (K, r, c)
        V = self._vander(pts)  # (K, M)
        coef, *_ = np.linalg.lstsq(V, vals.reshape(len(pts), -1), rcond=None)
        self.coef = coef.reshape((M,) + vals.shape[1:])
        chk = self.center + self.scale * rng.uniform(-1, 1, size=(8, s))
        ref = np.array([fn(p) for p in chk])
        err = np.abs(np.tensordot(self._vander(chk), self.coef, axes=1) - ref).max()
        self.exact = bool(err <= 1e-9 * max(1.0, np.abs(ref).max()))
        self.fn = fn
        self.zero = not np.any(np.abs(self.coef) > 1e-14 * max(1.0, np.abs(self.coef).max()))

    def _vander(self, pts):
        r = (np.atleast_2d(pts) - self.center) / self.scale
        return np.prod(r[:, None, :] ** self.exps[None, :, :], axis=2)

    def __call__(self, rho: np.ndarray) -> np.ndarray:
        if not self.exact:
            return self.fn(rho)
        return np.tensordot(self._vander(rho)[0], self.coef, axes=1)


@dataclass
class _Blocks:
    """Right-multiplying blocks at one rho: out = Z@LZ + Zd@LZd + W@LW + P@(Z@NZ + ...) + P@P@(...).
    Each entry is (source, full matrix (q, n_out), contiguous state columns (q, 2n))."""
    L: list  # [(source, matrix, matrix_dz) ...] local
    N1: list  # neighbour
    N2: list  # second-order neighbour (only if Assumption 3.1 is violated)


class Network:
    """A compiled N-agent closed loop: plant, controller and topology family.

    plant: :class:`lpvctrl.model.plant.Plant`; controller: :class:`lpvctrl.model.controller.Controller`;
    patterns: list of m (N, N) arrays or sparse matrices (symmetric); eigenvalues: (m, N) if
    known (else computed for N <= 2000, bounded by Gershgorin beyond). Raises ValueError if the
    controller does not fit the plant or the pattern spectra leave the design range.
    """

    def __init__(self, plant, controller, patterns: Sequence, eigenvalues: np.ndarray | None = None):
        controller.check_plant(plant)
        if tuple(controller.params) != tuple(plant.params):
            raise ValueError(f"controller.params: expected {list(plant.params)}, given {list(controller.params)}")
        self.plant, self.ctrl = plant, controller
        pats = [sp.csr_array(P, dtype=float) for P in patterns]
        if not pats:
            raise ValueError("patterns: expected at least one topology, given none")
        N = pats[0].shape[0]
        for k, P in enumerate(pats):
            if P.shape != (N, N):
                raise ValueError(f"patterns[{k}]: expected shape ({N}, {N}), given {P.shape}")
            if abs(P - P.T).max() > 1e-9 * max(1.0, abs(P).max()):
                raise ValueError(f"patterns[{k}]: expected a symmetric matrix (Assumption 2.2)")
        self.patterns, self.N, self.m = pats, N, len(pats)
        lo, hi = plant.lam_range
        if eigenvalues is None:
            if N <= 2000:
                eigenvalues = np.stack([np.linalg.eigvalsh(P.toarray()) for P in pats])
            else:  # Gershgorin: conservative interval per pattern
                d = np.stack([P.diagonal() for P in pats])
                r = np.stack([np.asarray(abs(P).sum(axis=1)).ravel() for P in pats]) - np.abs(d)
                eigenvalues = np.concatenate([d - r, d + r], axis=1)
        eigenvalues = np.asarray(eigenvalues, float)
        if eigenvalues.min() < lo - 1e-9 or eigenvalues.max() > hi + 1e-9:
            raise ValueError(f"patterns: eigenvalues span [{eigenvalues.min():.6g}, {eigenvalues.max():.6g}], "
                             f"outside the design range [{lo}, {hi}] that the controller is certified for")
        self.eigenvalues = eigenvalues
        n, nu, ny, nz, nw = plant.n, plant.nu, plant.ny, plant.nz, plant.nw
        self.n, self.nu, self.ny, self.nz, self.nw = n, nu, ny, nz, nw
        self.rows = {"dZ": slice(0, 2 * n), "u": slice(2 * n, 2 * n + nu),
                     "y": slice(2 * n + nu, 2 * n + nu + ny), "z": slice(2 * n + nu + ny, 2 * n + nu + ny + nz)}
        self.n_out = 2 * n + nu + ny + nz
        box = plant.box
        self._maps = {}
        memo: dict[bytes, list] = {}

        def direct(r):
            key = np.asarray(r, float).tobytes()
            if key not in memo:
                memo[key] = self._direct(r)
            return memo[key]

        for order in range(3):
            for src in ("Z", "Zd", "W"):
                fm = _PolyMap(lambda r, o=order, s_=src: direct(r)[o][s_], box.lower, box.upper)
                if not fm.zero:
                    fm.fn = lambda r, o=order, s_=src: self._direct(r)[o][s_]
                    self._maps[(order, src)] = fm
        self._cache_rho = None
        self._cache = None
        # all maps in one coefficient matrix: blocks(rho) = monomials(rho) @ coef_flat
        fms = list(self._maps.values())
        self._exact = all(fm.exact for fm in fms)
        self._layout = []
        off = 0
        for key, fm in self._maps.items():
            shp = fm.coef.shape[1:]
            self._layout.append((key, off, shp))
            off += int(np.prod(shp))
        self._ref = fms[0] if fms else None
        self._coef_flat = (np.concatenate([fm.coef.reshape(fm.coef.shape[0], -1) for fm in fms], axis=1)
                           if fms else None)

    def monomials(self, rho) -> np.ndarray:
        """Monomial vectors of rho: (K, s) -> (K, M) (used with :meth:`blocks`)."""
        if self._ref is None:
            return np.zeros((np.atleast_2d(rho).shape[0], 0))
        return self._ref._vander(np.atleast_2d(np.asarray(rho, float)))

    # -- direct (slow, exact) evaluation of the linear map at rho ------------------------
    def _direct(self, rho) -> list[dict[str, np.ndarray]]:
        """[order0, order1, order2] dicts src -> (q_src, n_out) right-multiplying matrices."""
        p, g = self.plant, self.ctrl.at(rho)
        n, nu, ny, nw = self.n, self.nu, self.ny, self.nw
        part = lambda k: p.part(k, rho)
        # column-vector maps from v = [x, xk, xd, xkd, w] (4n + nw) to each signal, per order
        q = 4 * n + nw
        Ix = np.zeros((n, q)); Ix[:, :n] = np.eye(n)
        Ik = np.zeros((n, q)); Ik[:, n:2 * n] = np.eye(n)
        Ixd = np.zeros((n, q)); Ixd[:, 2 * n:3 * n] = np.eye(n)
        Ikd = np.zeros((n, q)); Ikd[:, 3 * n:4 * n] = np.eye(n)
        Iw = np.zeros((nw, q)); Iw[:, 4 * n:] = np.eye(nw)

        Y0 = part("C_a21") @ Ix + part("C_a22") @ Ixd + part("D_a21") @ Iw
        Y1 = part("C_b21") @ Ix + part("C_b22") @ Ixd + part("D_b21") @ Iw
        U0 = g["Ca"] @ Ik + g["Da"] @ Y0
        U1 = g["Da"] @ Y1 + g["Cb"] @ Ikd
        X0 = part("A_a1") @ Ix + part("A_a2") @ Ixd + part("B_a1") @ Iw + part("B_a2") @ U0
        X1 = (part("B_a2") @ U1 + part("A_b1") @ Ix + part("A_b2") @ Ixd + part("B_b1") @ Iw
              + part("B_b2") @ U0)
        X2 = part("B_b2") @ U1
        K0 = g["Ma"] @ Ik + g["Ba"] @ Y0
        K1 = g["Ba"] @ Y1 + g["Mb"] @ Ikd
        K2 = np.zeros_like(K0)
        Z0 = part("C_a11") @ Ix + part("C_a12") @ Ixd + part("D_a11") @ Iw + part("D_a12") @ U0
        Z1 = (part("D_a12") @ U1 + part("C_b11") @ Ix + part("C_b12") @ Ixd + part("D_b11") @ Iw
              + part("D_b12") @ U0)
        Z2 = part("D_b12") @ U1
        zero_u = np.zeros((nu, q)); zero_y = np.zeros((ny, q))
        orders = [np.vstack([X0, K0, U0, Y0, Z0]), np.vstack([X1, K1, U1, Y1, Z1]),
                  np.vstack([X2, K2, zero_u, zero_y, Z2])]
        out = []
        for Mo in orders:
            out.append({"Z": Mo[:, :2 * n].T.copy(), "Zd": Mo[:, 2 * n:4 * n].T.copy(), "W": Mo[:, 4 * n:].T.copy()})
        return out

    def blocks(self, rho, mono: np.ndarray | None = None) -> _Blocks:
        """Right-multiplying blocks at rho (cached for the last rho); ``mono`` (M,) the
        precomputed monomials of rho (optional, faster)."""
        rho = np.asarray(rho, float)
        if self._cache_rho is not None and np.array_equal(rho, self._cache_rho):
            return self._cache
        lists = ([], [], [])
        if self._exact and self._coef_flat is not None:
            v = self.monomials(rho)[0] if mono is None else mono
            flat = v @ self._coef_flat
            for (order, src), off, shp in self._layout:
                M = flat[off:off + shp[0] * shp[1]].reshape(shp)
                lists[order].append((src, M, np.ascontiguousarray(M[:, :2 * self.n])))
        else:
            for (order, src), fm in self._maps.items():
                M = fm(rho)
                lists[order].append((src, M, np.ascontiguousarray(M[:, :2 * self.n])))
        self._cache_rho, self._cache = rho.copy(), _Blocks(*lists)
        return self._cache

    def neighbours(self, i: int, sigma: int) -> np.ndarray:
        """Agents j with P^sigma_ij != 0 (i included when P_ii != 0)."""
        P = self.patterns[sigma]
        return np.sort(P.indices[P.indptr[i]:P.indptr[i + 1]][P.data[P.indptr[i]:P.indptr[i + 1]] != 0])

    def evaluate(self, rho, sigma: int, Z: np.ndarray, Zd: np.ndarray, W: np.ndarray | None,
                 full: bool = True, mono: np.ndarray | None = None) -> np.ndarray:
        """The linear map at one instant: Z, Zd: (N, 2n), W: (N, nw) or None ->
        (N, n_out) columns [x', xk', u, y, z] (full) or (N, 2n) [x', xk'] (``full=False``)."""
        b = self.blocks(rho, mono)
        src = {"Z": Z, "Zd": Zd, "W": W}
        out = None
        for s_, M, Mdz in b.L:
            if src[s_] is None:
                continue
            term = src[s_] @ (M if full else Mdz)
            out = term if out is None else out + term
        P = self.patterns[sigma]
        for lst, power in ((b.N1, 1), (b.N2, 2)):
            acc = None
            for s_, M, Mdz in lst:
                if src[s_] is None:
                    continue
                term = src[s_] @ (M if full else Mdz)
                acc = term if acc is None else acc + term
            if acc is not None:
                for _ in range(power):
                    acc = P @ acc
                out = acc if out is None else out + acc
        if out is None:
            out = np.zeros((Z.shape[0], self.n_out if full else 2 * self.n))
        return out

    # -- per-agent scheduling (MATH §9.3): agent i's rows at its own rho_i ------------------
    def _agent_stacks(self):
        """Affine coefficient stacks of the staged per-agent map (built once, exact: every
        stage is linear in the plant parts or the controller gains, which are affine in rho).

        Row-per-agent, right-multiplying, stacked over (1, rho_1, ..., rho_s) along the input
        rows, so that for inputs V (N, q) and per-agent rho (N, s) the stage output is
        ``[V, rho_1 V, ..., rho_s V] @ S`` with S ((s+1) q, r):

        * measurement:  [x, xd, w, (P x), (P xd), (P w)]            -> y        (plant rho_i)
        * controller:   [xk, y, (P xkd)]                             -> [u, xk'] (controller rho)
        * dynamics:     [x, xd, w, u, (P x), (P xd), (P w), (P u)]  -> [x', z]  (plant rho_i)

        Neighbour sums (P v)_i = sum_k P_ik v_k are formed first and then multiplied by the
        receiver's coefficients (agent i applies its own A_b(rho_i), B_b2(rho_i), Mb(rho_i),
        ... to what it receives), which is the per-agent network of MATH §9.3.
        """
        if getattr(self, "_stacks", None) is not None:
            return self._stacks
        p, g = self.plant, self.ctrl.gains
        s = p.box.s

        def part(key):  # (s+1, q, r) right-multiplying stack of plant part `key`
            c = np.asarray(p.parts[key], float)
            return np.transpose(c, (0, 2, 1))

        def gain(key):
            return np.transpose(np.asarray(g[key], float), (0, 2, 1))

        def block(rows, cols):
            """rows: list of lists of stacks (or None = zero) -> (s+1, sum q, sum r)."""
            qs = [next(b.shape[1] for b in r if b is not None) for r in rows]
            rs = [next(rows[i][j].shape[2] for i in range(len(rows)) if rows[i][j] is not None)
                  for j in range(len(cols))]
            out = np.zeros((s + 1, sum(qs), sum(rs)))
            qo = np.concatenate([[0], np.cumsum(qs)]).astype(int)
            ro = np.concatenate([[0], np.cumsum(rs)]).astype(int)
            for i, r in enumerate(rows):
                for j, b in enumerate(r):
                    if b is not None:
                        out[:, qo[i]:qo[i + 1], ro[j]:ro[j + 1]] = b
            return out

        def flat(S):  # (s+1, q, r) -> ((s+1) q, r) matching [V, rho_1 V, ...]
            return np.ascontiguousarray(S.reshape(-1, S.shape[2]))

        Ymeas = block([[part("C_a21")], [part("C_a22")], [part("D_a21")],
                       [part("C_b21")], [part("C_b22")], [part("D_b21")]], ["y"])
        Kctl = block([[gain("Ca"), gain("Ma")], [gain("Da"), gain("Ba")], [gain("Cb"), gain("Mb")]], ["u", "xk"])
        Xdyn = block([[part("A_a1"), part("C_a11")], [part("A_a2"), part("C_a12")], [part("B_a1"), part("D_a11")],
                      [part("B_a2"), part("D_a12")],
                      [part("A_b1"), part("C_b11")], [part("A_b2"), part("C_b12")], [part("B_b1"), part("D_b11")],
                      [part("B_b2"), part("D_b12")]], ["x", "z"])
        n = self.n
        self._stacks = {"y": flat(Ymeas), "k": flat(Kctl), "k_stack": Kctl, "x": flat(Xdyn),
                        "x_only": flat(Xdyn[:, :, :n])}
        return self._stacks

    @staticmethod
    def _aug(V: np.ndarray, rho: np.ndarray) -> np.ndarray:
        """[V, rho_1 V, ..., rho_s V]: (N, q), (N, s) -> (N, (s+1) q)."""
        return np.concatenate([V] + [rho[:, j:j + 1] * V for j in range(rho.shape[1])], axis=1)

    def evaluate_agents(self, rho_plant, rho_ctrl, sigma: int, Z: np.ndarray, Zd: np.ndarray,
                        W: np.ndarray | None, full: bool = True) -> np.ndarray:
        """The network map with a scheduling vector per agent: rho_plant (N, s) for agent i's
        plant, rho_ctrl (N, s) for its controller, or (s,) one rho for every controller (MATH §9.3); Z, Zd: (N, 2n), W: (N, nw) or
        None -> (N, n_out) columns [x', xk', u, y, z] (full) or (N, 2n) [x', xk']. With every
        row of rho_plant and rho_ctrl equal to rho it equals :meth:`evaluate` at rho (to
        rounding: the staged and the compiled forms sum in different orders)."""
        st = self._agent_stacks()
        N, n = Z.shape[0], self.n
        rp = np.asarray(rho_plant, float).reshape(N, -1)
        rc = np.asarray(rho_ctrl, float)
        W = np.zeros((N, self.nw)) if W is None else W
        P = self.patterns[sigma]
        X, XK, Xd, XKd = Z[:, :n], Z[:, n:], Zd[:, :n], Zd[:, n:]
        local = np.concatenate([X, Xd, W], axis=1)
        nb = P @ np.concatenate([local, XKd], axis=1)  # one sparse product for all received terms
        q = local.shape[1]
        y = self._aug(np.concatenate([local, nb[:, :q]], axis=1), rp) @ st["y"]
        ctl_in = np.concatenate([XK, y, nb[:, q:]], axis=1)
        if rc.ndim == 1:  # one controller rho for every agent: evaluate the gains once
            S = st["k_stack"]
            M = S[0].copy()
            for j in range(rc.size):
                M += rc[j] * S[j + 1]
            uk = ctl_in @ M
        else:
            uk = self._aug(ctl_in, rc.reshape(N, -1)) @ st["k"]
        u = uk[:, :self.nu]
        Pu = P @ u
        xz = self._aug(np.concatenate([local, u, nb[:, :q], Pu], axis=1), rp) @ (st["x"] if full else st["x_only"])
        if not full:
            return np.concatenate([xz, uk[:, self.nu:]], axis=1)
        return np.concatenate([xz[:, :n], uk[:, self.nu:], u, y, xz[:, n:]], axis=1)

    def stiffness(self) -> float:
        """Largest |eigenvalue| of the frozen modal closed loop (delay set to zero and kept
        apart) over the box vertices and lambda in {lam_min, lam_max}: a bound for the step."""
        r = 0.0
        lam = (float(self.eigenvalues.min()), float(self.eigenvalues.max()))
        for rho in self.plant.box.vertices():
            d = self._direct(rho)
            n2 = 2 * self.n
            for lm in lam:
                A = d[0]["Z"][:, :n2].T + lm * d[1]["Z"][:, :n2].T + lm * lm * d[2]["Z"][:, :n2].T
                Ad = d[0]["Zd"][:, :n2].T + lm * d[1]["Zd"][:, :n2].T + lm * lm * d[2]["Zd"][:, :n2].T
                r = max(r, np.abs(np.linalg.eigvals(A)).max(), np.abs(np.linalg.eigvals(A + Ad)).max())
        return float(r)


# ============================================================================ results
@dataclass
class SimResult:
    """A finished run. Arrays (time first), see RESULT_FIELDS; meta: JSON-able dict;
    z_l2, w_l2: ||z||_2 and ||w||_2 over the whole run (trapezoid on every step, all agents)."""
    t: np.ndarray
    x: np.ndarray
    xk: np.ndarray
    u: np.ndarray
    y: np.ndarray
    z: np.ndarray
    w: np.ndarray
    sigma: np.ndarray
    rho: np.ndarray
    tau: np.ndarray
    z_l2: float
    w_l2: float
    meta: dict
    rho_common: np.ndarray | None = None

    def __post_init__(self) -> None:
        # a common-rho result (rho (T, s), as files before per-agent rho): rho_common = rho,
        # and rho repeated for every agent
        r = np.asarray(self.rho)
        if r.ndim == 2:
            N = np.asarray(self.x).shape[1]
            if self.rho_common is None:
                self.rho_common = r
            self.rho = np.repeat(r[:, None, :], N, axis=1)
        elif self.rho_common is None:
            raise ValueError(f"rho_common: expected the common rho_bar (T, s) beside a per-agent rho {r.shape}")

    @property
    def gain(self) -> float:
        """||z||_2 / ||w||_2 (nan when w = 0)."""
        return self.z_l2 / self.w_l2 if self.w_l2 > 0 else float("nan")

    def save(self, path: str | Path) -> Path:
        """Write an .npz atomically (temp file + os.replace), byte-identical for identical runs."""
        from lpvctrl.atomic import atomic_output

        path = Path(path)
        arrays = {k: getattr(self, k) for k in RESULT_FIELDS}
        arrays["z_l2"] = np.array(self.z_l2)
        arrays["w_l2"] = np.array(self.w_l2)
        meta = dict(self.meta, fields=RESULT_FIELDS)
        arrays["meta"] = np.array(json.dumps(meta, sort_keys=True))
        with atomic_output(path) as tmp, zipfile.ZipFile(tmp, "w", zipfile.ZIP_STORED) as zf:
            for name, arr in arrays.items():
                buf = io.BytesIO()
                np.lib.format.write_array(buf, np.asanyarray(arr), allow_pickle=False)
                info = zipfile.ZipInfo(name + ".npy", date_time=(1980, 1, 1, 0, 0, 0))
                zf.writestr(info, buf.getvalue())
        return path


def load_run(path: str | Path) -> SimResult:
    """Read a run file written by :meth:`SimResult.save`."""
    with np.load(path, allow_pickle=False) as d:
        meta = json.loads(str(d["meta"]))
        arrays = {k: d[k] for k in RESULT_FIELDS if k in d.files}  # files before rho_common: see SimResult
        return SimResult(**arrays, z_l2=float(d["z_l2"]), w_l2=float(d["w_l2"]), meta=meta)


# ============================================================================ simulate
def default_step(net: Network) -> float:
    """Largest step in (0.05, 0.02, 0.01, ...) with h * r <= 0.5 (r = :meth:`Network.stiffness`)
    and h <= tau_bar / 8."""
    r = net.stiffness()
    tb = net.plant.delay.tau_bar
    for h in _NICE_STEPS:
        if h * r <= 0.5 and (tb <= 0 or h <= tb / 8):
            return h
    return _NICE_STEPS[-1]


def check_step(net: Network, h: float) -> None:
    """Raise ValueError if the step h does not resolve the delay buffer or is outside RK4's
    stability region for the fastest frozen closed-loop mode."""
    if not (isinstance(h, (int, float, np.floating)) and math.isfinite(h) and h > 0):
        raise ValueError(f"step: expected a positive step (s), given {h!r}")
    tb = net.plant.delay.tau_bar
    if tb > 0 and h > tb / 4:
        raise ValueError(f"step: h = {h} s does not resolve the delay buffer: expected h <= tau_bar / 4 = "
                         f"{tb / 4:.6g} s (at least 4 samples across the longest delay {tb} s)")
    r = net.stiffness()
    if h * r > 2.5:
        raise ValueError(f"step: h = {h} s is too large for the fastest closed-loop mode |eig| = {r:.4g} 1/s: "
                         f"expected h <= {2.5 / r:.4g} s (RK4 stability, h |eig| <= 2.5)")


def _history_fn(N, n, x0, xk0):
    def part(v, name):
        if v is None:
            return lambda t: np.zeros((N, n))
        if callable(v):
            def f(t):
                a = np.asarray(v(t), float)
                if a.shape != (N, n):
                    raise ValueError(f"{name}: history function must return ({N}, {n}), returned {a.shape}")
                return a
            return f
        a = np.asarray(v, float)
        try:
            a = np.broadcast_to(a, (N, n)).copy()
        except ValueError:
            raise ValueError(f"{name}: expected an array broadcastable to ({N}, {n}) or a function of t, "
                             f"given shape {a.shape}") from None
        return lambda t: a
    fx, fk = part(x0, "x0"), part(xk0, "xk0")
    return lambda t: np.concatenate([fx(t), fk(t)], axis=1)


def _offsets_plan(rho_offsets, N: int, s: int):
    """Normalise ``rho_offsets`` to (kind, object): None, ("held", RhoOffsets) or ("call", fn)."""
    if rho_offsets is None:
        return None, None
    if isinstance(rho_offsets, RhoOffsets):
        if rho_offsets.values.shape[1:] != (N, s):
            raise ValueError(f"rho_offsets: expected offsets of shape (K, {N}, {s}) (N agents, s parameters), "
                             f"given {rho_offsets.values.shape}")
        return "held", rho_offsets
    if callable(rho_offsets):
        def fn(t, _f=rho_offsets):
            a = np.asarray(_f(float(t)), float)
            if a.shape != (N, s):
                raise ValueError(f"rho_offsets: the function must return shape ({N}, {s}) (N agents, s parameters), "
                                 f"returned {a.shape} at t = {t:.6g}")
            if not np.all(np.isfinite(a)):
                raise ValueError(f"rho_offsets: the function returned a non-finite offset at t = {t:.6g}")
            return a
        return "call", fn
    a = np.asarray(rho_offsets, float)
    try:
        a = np.broadcast_to(a, (N, s))
    except ValueError:
        raise ValueError(f"rho_offsets: expected a RhoOffsets schedule, a function t -> ({N}, {s}) or an array "
                         f"broadcastable to ({N}, {s}), given shape {a.shape}") from None
    return "held", RhoOffsets(np.array([0.0]), a[None], f"constant offsets max |delta| = {np.abs(a).max(axis=0).tolist()}")


def simulate(net: Network, schedule: Schedule, switching: Switching, duration: float, *,
             step: float | None = None, disturbance: Disturbance | None = None,
             x0=None, xk0=None, t0: float = 0.0, record_every: int = 1, blowup: float = 1e8,
             meta: dict[str, Any] | None = None, progress: bool = False,
             blas_threads: int | None = 1, delay: DelayProfile | None = None,
             rho_offsets=None, controller_rho: str = "own") -> SimResult:
    """Integrate the network from t0 to t0 + duration.

    net: compiled :class:`Network`; schedule: the common rho_bar(t); switching: sigma(t) (modes
    in 0..m-1); disturbance: w(t) (None: zero); x0, xk0: initial histories for t <= t0 (arrays
    broadcastable to (N, n) or functions t -> (N, n); defaults zero); step: h (default
    :func:`default_step`); record_every: keep every k-th step in the result arrays (norms use
    every step); blowup: |state| that counts as divergence (raises :class:`DivergenceError`).
    blas_threads: BLAS threads during the run (default 1: the per-agent matrices are at most a
    few dozen wide, and threads only contend on a shared machine; None leaves BLAS alone).

    delay: a :class:`lpvctrl.netsim.signals.DelayProfile` (default :class:`PlantDelay`, the
    plant's tau(rho_bar(t))). Every link uses x(t - tau(t)), read from the history buffer at
    that instant (on or off the step grid; for :class:`SampledExchange` it is the send instant
    of the sample in use). Jumps of a sample-and-hold profile are taken as left limits by the
    stage that ends a step and as right limits by the next step (as for sigma), so holds whose
    jumps fall on the step grid are integrated exactly (a SampledExchange arrival within 1e-9 h
    of a grid point is taken at it). Before running, tau is checked to lie in
    [0, bound] (the plant's tau_bar for the default, the profile's own bound otherwise); the
    meta records the profile, ``tau_bound`` and the observed ``tau_max`` (compare them with the
    certificate's delay coverage; ``delay_rate_bounded`` False means only an any-rate, Q = 0,
    certificate covers the run).

    rho_offsets: per-agent scheduling (MATH §9.3): agent i's plant runs on rho_bar(t) +
    delta_i(t). A :class:`RhoOffsets` (piecewise constant, held over each step at its value at
    the step start, like sigma), an array broadcastable to (N, s) (constant), or a function
    t -> (N, s) (evaluated at every stage time: give a smooth one). controller_rho: "own" (each
    controller on its agent's rho_i, the physical case) or "common" (controllers on rho_bar).
    The delay always uses rho_bar. Stages where every offset is zero use the compiled common-rho
    map (bit-for-bit the run without offsets); others the per-agent map
    (:meth:`Network.evaluate_agents`). Meta records ``mismatch_max`` (s,), the largest |delta|.

    The run ends at the first step point at or after t0 + duration (n_steps = ceil(duration / h)).
    Returns :class:`SimResult` with T = floor(n_steps / record_every) + 1 samples; ``rho`` is
    (T, N, s) (each agent's plant), ``rho_common`` (T, s), ``tau`` (T,).
    """
    if blas_threads is not None:
        from threadpoolctl import threadpool_limits

        with threadpool_limits(limits=int(blas_threads), user_api="blas"):
            return simulate(net, schedule, switching, duration, step=step, disturbance=disturbance,
                            x0=x0, xk0=xk0, t0=t0, record_every=record_every, blowup=blowup,
                            meta=meta, progress=progress, blas_threads=None, delay=delay,
                            rho_offsets=rho_offsets, controller_rho=controller_rho)
    if not (isinstance(duration, (int, float, np.floating)) and math.isfinite(duration) and duration >= 0):
        raise ValueError(f"duration: expected a non-negative number of seconds, given {duration!r}")
    if isinstance(record_every, bool) or not isinstance(record_every, (int, np.integer)) or record_every < 1:
        raise ValueError(f"record_every: expected a positive integer, given {record_every!r}")
    if controller_rho not in ("own", "common"):
        raise ValueError(f"controller_rho: expected 'own' (each controller on its agent's rho_i) or 'common' "
                         f"(controllers on rho_bar), given {controller_rho!r}")
    profile = PlantDelay() if delay is None else delay
    if not isinstance(profile, DelayProfile):
        raise ValueError(f"delay: expected a delay profile (PlantDelay, ConstantDelay, FunctionDelay, "
                         f"SampledExchange), given {type(delay).__name__}")
    plant = net.plant
    h = default_step(net) if step is None else float(step)
    check_step(net, h)
    switching.check_family(net.m)
    N, n, s_par = net.N, net.n, plant.box.s
    off_kind, offsets = _offsets_plan(rho_offsets, N, s_par)
    n_steps = int(math.ceil(duration / h - 1e-9))  # ends at the first step point >= t0 + duration
    t_grid = t0 + h * np.arange(n_steps + 1)
    # validate the schedule on stage times (step points and midpoints) before running
    stage_t = t0 + 0.5 * h * np.arange(2 * n_steps + 1)
    schedule.check(plant.box, stage_t)
    sig_grid = np.asarray(switching.sigma(t_grid), dtype=np.int64).reshape(-1)
    wfun = None
    if disturbance is not None and (disturbance.terms or disturbance.full):
        wfun = disturbance.bind(N, net.nw)
    rho_all, _ = schedule.sample(stage_t)
    # delay at every stage (right-continuous) and its left limit at the step ends
    if isinstance(profile, PlantDelay):
        tau_all = np.asarray(plant.delay.tau(rho_all), float).reshape(-1)
        tau_left = tau_all[2::2]
    elif isinstance(profile, SampledExchange):
        # slope-1 sawtooth: read it eps = 1e-9 h after each stage (right value) and eps before
        # each step end (left limit) and shift back, so that an arrival computed a rounding
        # error away from a grid point (s_k + tau_c vs t0 + k h) is taken at that point
        eps = 1e-9 * h
        age = lambda tt: np.asarray(profile.age(tt, schedule=schedule, plant_delay=plant.delay, t0=t0), float)
        tau_all = age(stage_t + eps) - eps
        tau_left = age(t_grid[1:] - eps) + eps
    else:
        tau_all = np.asarray(profile.age(stage_t, schedule=schedule, plant_delay=plant.delay, t0=t0), float)
        tau_left = np.asarray(profile.age(t_grid[1:], schedule=schedule, plant_delay=plant.delay, t0=t0,
                                          side="left"), float)
    tau_bound = float(profile.bound(plant.delay))
    both = np.concatenate([tau_all, tau_left])
    tol = 1e-12 * max(1.0, tau_bound)
    for arr, times, side in ((tau_all, stage_t, ""), (tau_left, t_grid[1:], " (left limit)")):
        bad = (arr < -tol) | (arr > tau_bound + tol)
        if np.any(bad):
            k = int(np.argmax(bad))
            raise ValueError(f"delay: {profile.description} leaves [0, {tau_bound:.6g}] s: tau = {arr[k]:.6g} s "
                             f"at t = {times[k]:.6g} s{side}")
    tau_all = np.clip(tau_all, 0.0, None)
    tau_left = np.clip(tau_left, 0.0, None)
    mono_all = net.monomials(rho_all)

    buf = DelayBuffer(N, 2 * n, history=max(plant.delay.tau_bar, tau_bound) + 3 * h, dt=h)
    hist = _history_fn(N, n, x0, xk0)
    buf.set_history(hist)
    Z = hist(t0).copy()

    def W(t):
        if wfun is None:
            return None
        w = wfun(t)
        return w if np.any(w) else None

    # per-agent offsets: held per step (piece index per step point) or a function of t
    if off_kind == "held":
        piece_grid = offsets.piece(t_grid)
        mis_max = np.abs(offsets.values[np.unique(piece_grid)]).max(axis=(0, 1))
    else:
        piece_grid = None
        mis_max = np.zeros(s_par)
    common_ctrl = controller_rho == "common"

    def delta_of(k: int, k2: int):
        """Offsets (N, s) used by stage k2 of step k (None: none)."""
        nonlocal mis_max
        if off_kind == "held":
            return offsets.values[piece_grid[k]]
        if off_kind == "call":
            d = offsets(stage_t[k2])
            mis_max = np.maximum(mis_max, np.abs(d).max(axis=0))
            return d
        return None

    def f(k2: int, Zs, sigma, full, tau, delta):
        """Stage at half-step index k2 (time t0 + k2 h/2) with delay tau and offsets delta."""
        t = stage_t[k2]
        Zd = buf.at(t - tau, extrapolate=h)
        if delta is None or not delta.any():
            return net.evaluate(rho_all[k2], sigma, Zs, Zd, W(t), full=full, mono=mono_all[k2])
        rp = rho_all[k2] + delta
        rc = rho_all[k2] if common_ctrl else rp
        return net.evaluate_agents(rp, rc, sigma, Zs, Zd, W(t), full=full)

    rec_idx = np.arange(0, n_steps + 1, record_every)
    T = rec_idx.size
    shapes = {"x": (T, N, n), "xk": (T, N, n), "u": (T, N, net.nu), "y": (T, N, net.ny),
              "z": (T, N, net.nz), "w": (T, N, net.nw)}
    out = {k: np.zeros(s) for k, s in shapes.items()}
    rho_rec = np.repeat(rho_all[2 * rec_idx][:, None, :], N, axis=1)  # (T, N, s)
    rows = net.rows
    z2 = np.zeros(n_steps + 1)
    w2 = np.zeros(n_steps + 1)

    def record(k, F, t, delta):
        wt = W(t)
        z2[k] = float(np.sum(F[:, rows["z"]] ** 2))
        w2[k] = 0.0 if wt is None else float(np.sum(wt ** 2))
        if k % record_every == 0:
            r = k // record_every
            out["x"][r] = Z[:, :n]
            out["xk"][r] = Z[:, n:]
            out["u"][r] = F[:, rows["u"]]
            out["y"][r] = F[:, rows["y"]]
            out["z"][r] = F[:, rows["z"]]
            if wt is not None:
                out["w"][r] = wt
            if delta is not None:
                rho_rec[r] += delta

    d0 = delta_of(0, 0)
    F = f(0, Z, int(sig_grid[0]), True, tau_all[0], d0)
    buf.push(t0, Z, F[:, rows["dZ"]])
    record(0, F, t0, d0)
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=n_steps, unit="step", desc=f"simulate N={N}", mininterval=0.5)
    dz = rows["dZ"]
    for k in range(n_steps):
        sig = int(sig_grid[k])
        dm = delta_of(k, 2 * k + 1)
        de = delta_of(k, 2 * k + 2) if off_kind == "call" else dm
        k1 = F[:, dz]
        k2 = f(2 * k + 1, Z + (0.5 * h) * k1, sig, False, tau_all[2 * k + 1], dm)
        k3 = f(2 * k + 1, Z + (0.5 * h) * k2, sig, False, tau_all[2 * k + 1], dm)
        k4 = f(2 * k + 2, Z + h * k3, sig, False, tau_left[k], de)
        Z = Z + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        # left derivative at t_{k+1} (this step's topology, delay left limit and offsets)
        F = f(2 * k + 2, Z, sig, True, tau_left[k], de)
        amax = np.abs(Z).max()
        if not np.isfinite(amax) or amax > blowup:
            bad = np.where(np.isfinite(Z), np.abs(Z), np.inf).max(axis=1)
            raise DivergenceError(t_grid[k + 1], int(np.argmax(bad)), float(bad.max()))
        buf.push(t_grid[k + 1], Z, F[:, dz])
        d_next = de
        if off_kind == "held" and k + 1 <= n_steps and piece_grid[k + 1] != piece_grid[k]:
            d_next = offsets.values[piece_grid[k + 1]]
        if sig_grid[k + 1] != sig or tau_all[2 * k + 2] != tau_left[k] or d_next is not de:
            F = f(2 * k + 2, Z, int(sig_grid[k + 1]), True, tau_all[2 * k + 2], d_next)
        record(k + 1, F, t_grid[k + 1], d_next)
        if bar is not None and (k + 1) % max(1, n_steps // 100) == 0:
            bar.update(max(1, n_steps // 100))
    if bar is not None:
        bar.close()
    trap = lambda a: float(np.sqrt(max(0.0, h * (a.sum() - 0.5 * (a[0] + a[-1]))))) if a.size > 1 else 0.0
    md = {
        "plant": plant.name, "controller_plant": net.ctrl.plant_name,
        "controller_gamma": net.ctrl.gamma, "N": N, "n": n, "step": h, "n_steps": n_steps,
        "record_every": int(record_every), "t0": t0, "duration": float(duration),
        "schedule": schedule.description, "switching": switching.description,
        "disturbance": disturbance.description if disturbance is not None else "none",
        "integrator": "RK4, cubic Hermite history (DelayBuffer), sigma held per step",
        "params": list(plant.params),
        "delay": profile.as_dict(), "tau_bound": tau_bound,
        "tau_max": float(both.max()) if both.size else 0.0,
        "delay_rate_bounded": bool(profile.rate_bounded),
        "rho_offsets": ("none" if off_kind is None else
                        offsets.description if off_kind == "held" else "user function delta(t)"),
        "controller_rho": controller_rho if off_kind is not None else "common (no offsets)",
        "mismatch_max": [float(v) for v in mis_max],
        # each agent's plant rho over the recorded samples: [min, max] per parameter (with
        # offsets rho_i may leave the box; MATH 9.3 only needs rho_bar inside it)
        "rho_agent_range": [[float(rho_rec[..., j].min()), float(rho_rec[..., j].max())] for j in range(s_par)],
    }
    md.update(meta or {})
    return SimResult(
        t=t_grid[rec_idx], sigma=sig_grid[rec_idx], rho=rho_rec, tau=tau_all[2 * rec_idx],
        z_l2=trap(z2), w_l2=trap(w2), meta=md, rho_common=rho_all[2 * rec_idx], **out)


# ============================================================================ one-call runs
def run(plant, controller, *, duration: float, agents: int | None = None,
        seed: np.random.Generator | int | None = None, schedule: Schedule | None = None,
        switching: Switching | None = None, switch_period: float | None = None,
        min_dwell: float | None = None, disturbance: Disturbance | None = None,
        step: float | None = None, initial: str | np.ndarray = "random", record_every: int = 1,
        progress: bool = False, delay: DelayProfile | None = None, rho_offsets=None,
        rho_mismatch=None, mismatch_period: float = 1.0, controller_rho: str = "own") -> SimResult:
    """Build the network for ``agents`` agents and simulate it, validating everything first.

    schedule: a Schedule, or a :class:`lpvctrl.model.plantopts.ScheduleSpec`; default the plant
    file's ``[schedule]`` or the default of its box (:func:`lpvctrl.netsim.signals.plant_schedule`);
    switching: explicit, else drawn from ``seed`` as the paper's (46)/(52) every ``switch_period``
    seconds (default: the schedule spec's switch period: the plant file's, else 1 s), or with
    ``min_dwell`` if given;
    initial: "random" (x uniform in [-1, 1] per agent and component from ``seed``, xk = 0, as a
    constant history), "zero", or an (N, n) array. delay, rho_offsets, controller_rho: see
    :func:`simulate`; rho_mismatch: D (s,) (or a scalar for s = 1) draws seeded random
    piecewise-constant offsets delta_ij ~ U[-D_j, D_j] redrawn every ``mismatch_period`` s
    (:func:`lpvctrl.netsim.signals.random_offsets`; not with rho_offsets). The random draws
    are, in order: the switching signal, the initial state, then the mismatch offsets; the same
    seed gives the same run (a SampledExchange carries its own seed).
    """
    from lpvctrl.model.plantopts import ScheduleSpec, schedule_spec_for
    from lpvctrl.netsim.signals import dwell_switching, paper_switching, random_offsets, schedule_from_spec

    if not (isinstance(duration, (int, float, np.floating)) and math.isfinite(duration) and duration >= 0):
        raise ValueError(f"duration: expected a non-negative number of seconds, given {duration!r}")
    pats, eig, pdesc = network_patterns(plant, agents)
    net = Network(plant, controller, pats, eig)
    h = default_step(net) if step is None else step
    check_step(net, h)
    spec = schedule if isinstance(schedule, ScheduleSpec) else schedule_spec_for(plant)
    sched = schedule if isinstance(schedule, Schedule) else schedule_from_spec(spec, plant.box)
    rng = np.random.default_rng(seed)
    per = None
    if switching is None:
        if min_dwell is not None:
            switching = dwell_switching(net.m, float(min_dwell), duration, rng)
        else:
            per = float(switch_period if switch_period is not None else spec.switch_period)
            switching = paper_switching(net.m, per, duration, rng)
    if isinstance(initial, str):
        if initial == "random":
            x0 = rng.uniform(-1.0, 1.0, size=(net.N, net.n))
        elif initial == "zero":
            x0 = np.zeros((net.N, net.n))
        else:
            raise ValueError(f"initial: expected 'random', 'zero' or an (N, n) array, given {initial!r}")
    else:
        x0 = np.asarray(initial, float)
        if x0.shape != (net.N, net.n):
            raise ValueError(f"initial: expected shape ({net.N}, {net.n}), given {x0.shape}")
    if rho_mismatch is not None:
        if rho_offsets is not None:
            raise ValueError("rho_mismatch: give either rho_mismatch (random offsets) or rho_offsets, not both")
        D = np.atleast_1d(np.asarray(rho_mismatch, float)).reshape(-1)
        if D.size != plant.box.s:
            raise ValueError(f"rho_mismatch: expected {plant.box.s} bounds, one per parameter {list(plant.params)}, "
                             f"given {D.size}: {D.tolist()}")
        rho_offsets = random_offsets(net.N, D, mismatch_period, duration, rng)
    seed_meta = seed if isinstance(seed, (int, np.integer)) or seed is None else "generator"
    return simulate(net, sched, switching, duration, step=h, disturbance=disturbance, x0=x0,
                    record_every=record_every, progress=progress, delay=delay, rho_offsets=rho_offsets,
                    controller_rho=controller_rho,
                    meta={"seed": None if seed_meta is None else (int(seed_meta) if not isinstance(seed_meta, str) else seed_meta),
                          "patterns": pdesc, "initial": initial if isinstance(initial, str) else "array",
                          "schedule": sched.description or "user schedule", "switch_period": per,
                          "controller_source": str(dict(controller.info).get("source", "file"))})


def controller_for(spec: str | Path, plant):
    """The controller named by ``spec`` ("published" or a controller JSON path), checked against
    the plant (dimensions and parameter names); ValueError otherwise."""
    from lpvctrl.model.controller import load_controller
    from lpvctrl.paper.published import published_for

    if str(spec) == "published":
        ctrl = published_for(plant)
    else:
        ctrl = load_controller(spec)
    ctrl.check_plant(plant)
    return ctrl


def run_to_file(plant_spec: str | Path, controller_spec: str | Path, out: str | Path, *,
                rerun: str | Path | None = None, disturbance: str | None = "none",
                disturbance_channels=None, disturbance_agents=None, schedule_option: str | None = None,
                **kw) -> SimResult:
    """Load plant and controller, validate, run (:func:`run`), then write ``out`` (.npz,
    atomically) and optionally a rerun recording. A run that fails writes nothing.
    schedule_option: a ``--schedule`` value (:func:`lpvctrl.netsim.signals.parse_schedule_option`)
    overriding the plant file's ``[schedule]``."""
    from lpvctrl.model.plantfile import load_plant
    from lpvctrl.netsim.signals import parse_disturbance

    out = Path(out)
    if out.suffix != ".npz":
        raise ValueError(f"out: expected a .npz file name, given {str(out)!r}")
    if rerun is not None and Path(rerun).suffix != ".rrd":
        raise ValueError(f"rerun: expected a .rrd file name, given {str(rerun)!r}")
    plant = load_plant(plant_spec)
    ctrl = controller_for(controller_spec, plant)
    dist = parse_disturbance(disturbance, disturbance_channels, disturbance_agents)
    if schedule_option is not None:
        from lpvctrl.netsim.signals import parse_schedule_option

        kw["schedule"] = parse_schedule_option(schedule_option, plant)
    res = run(plant, ctrl, disturbance=dist, **kw)
    res.meta["controller_spec"] = str(controller_spec) if str(controller_spec) == "published" else Path(controller_spec).name
    res.save(out)
    if rerun is not None:
        from lpvctrl.netsim.recording import write_recording

        pats, _, _ = network_patterns(plant, res.x.shape[1])
        write_recording(res, rerun, pats, param_names=list(plant.params))
    return res
