"""The compiled network (:mod:`lpvctrl.netsim.network`): the topology families (sparse circulants,
the plant's patterns at N agents) and :class:`Network`, the map [Z, Zd, W] -> [x', xk', u, y, z]
fitted once on polynomial coefficients in rho and checked against direct evaluation."""

from __future__ import annotations

import itertools
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from lpvctrl.model.patterns import circulant, circulant_eigenvalues

__all__ = ["Network", "sparse_circulant", "circulant_family", "network_patterns"]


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
