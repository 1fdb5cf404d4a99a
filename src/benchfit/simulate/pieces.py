"""The linear pieces of the 1D stick-slip system (Eq. 2) and their exact flows.

Between stick-slip events Eq. (2) is linear with harmonic forcing, so each piece has the
closed-form solution

    x(t0 + h) = x_p(t0 + h) + V exp(Lambda h) V^-1 (x0 - x_p(t0)),

with x_p the periodic particular solution and (Lambda, V) the eigen-decomposition of the
piece's matrix, computed once per piece. Any linear functional of the state is then a sum of
a few exponentials and one sinusoid in h, which the event search evaluates directly.

Pieces (state x = (u, u', y, y') in every case, nondimensional as in Eq. 1):

- slip with friction direction s = +-1: f_N = s in Eq. (2);
- stick: y = u - d with the offset d frozen; the combined Eq. (3) plus p d.
"""

import cmath
import copy
import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class SystemParams:
    """Nondimensional parameters of Eq. (2) and the harmonic drive q cos(Omega t)."""

    eps: float
    p: float
    xi1: float
    xi2: float
    q: float
    omega: float

    @property
    def c2(self):
        """The reinforcing tube's viscous term 2 xi2 sqrt(eps p) of Eq. (2)."""
        return 2.0 * self.xi2 * math.sqrt(self.eps * self.p)

    @property
    def zeta(self):
        """Combined damping xi1 + xi2 sqrt(eps p) of Eq. (3)."""
        return self.xi1 + self.xi2 * math.sqrt(self.eps * self.p)

    @property
    def period(self):
        return 2.0 * math.pi / self.omega


class SearchGrid:
    """Precomputed exponentials on the fixed event-search grid h = k dt of one piece.

    The grid is the same for every start time, so exp(lambda h) and exp(i Omega h) are
    tabulated once per piece: a window of the search is then one small matrix product.
    """

    def __init__(self, lam, omega, dt, n, lead):
        self.dt = dt
        self.n = n
        self.h_lead = np.asarray(lead, dtype=float) * dt
        self.h_uni = dt * np.arange(1, n + 1)
        self.E_lead = np.exp(np.multiply.outer(self.h_lead, lam))
        self.W_lead = np.exp(1j * omega * self.h_lead)
        self.E_uni = np.exp(np.multiply.outer(self.h_uni, lam))
        self.W_uni = np.exp(1j * omega * self.h_uni)
        self.span = dt * n
        self.E_span = np.exp(lam * self.span)
        self.W_span = cmath.exp(1j * omega * self.span)


class _Exponentials:
    """g(h) = Re(G exp(i Omega (t0 + h))) + g0 + Re(sum_k a_k exp(lambda_k h)): an event function."""

    __slots__ = ("G", "g0", "a", "lam", "phase0", "omega", "_gp", "_terms")

    def __init__(self, G, g0, a, lam, t0, omega):
        self.G = G
        self.g0 = g0
        self.a = a
        self.lam = lam
        self.phase0 = cmath.exp(1j * omega * t0)
        self.omega = omega
        self._gp = complex(G * self.phase0)
        self._terms = list(zip(a.tolist(), lam.tolist(), strict=True))

    def window(self, grid: SearchGrid, j):
        """Values on window j of the search grid: h = j span + (1..n) dt."""
        a = self.a * grid.E_span**j if j else self.a
        ph = self._gp * grid.W_span**j if j else self._gp
        return (ph * grid.W_uni).real + self.g0 + (grid.E_uni @ a).real

    def lead(self, grid: SearchGrid):
        return (self._gp * grid.W_lead).real + self.g0 + (grid.E_lead @ self.a).real

    def __call__(self, h):
        val = (self._gp * cmath.exp(1j * self.omega * h)).real + self.g0
        for a, lam in self._terms:
            val += (a * cmath.exp(lam * h)).real
        return val

    def value_and_slope(self, h):
        w = self._gp * cmath.exp(1j * self.omega * h)
        val = w.real + self.g0
        slope = (1j * self.omega * w).real
        for a, lam in self._terms:
            e = a * cmath.exp(lam * h)
            val += e.real
            slope += (lam * e).real
        return val, slope


def refine_root(fun, lo, hi, target=0.0, xtol=1e-14):
    """Root of fun(h) = target in [lo, hi]: safeguarded Newton with the analytic slope."""
    flo = fun(lo) - target
    fhi = fun(hi) - target
    if flo == 0.0:
        return lo
    if fhi == 0.0 or flo * fhi > 0.0:
        # the grid bracket can be off by rounding when fun ~ target at an end
        return hi if abs(fhi) <= abs(flo) else lo
    x = lo - flo * (hi - lo) / (fhi - flo)
    for _ in range(60):
        fx, dfx = fun.value_and_slope(x)
        fx -= target
        if fx == 0.0:
            return x
        if (fx < 0.0) == (flo < 0.0):
            lo, flo = x, fx
        else:
            hi = x
        step = fx / dfx if dfx != 0.0 else math.inf
        xn = x - step
        if not (lo < xn < hi):
            xn = 0.5 * (lo + hi)
        if abs(xn - x) <= xtol * (1.0 + abs(x)) or hi - lo <= xtol * (1.0 + abs(x)):
            return xn
        x = xn
    return x


def first_crossing(fun, grid: SearchGrid, hmax, crossed, lead=False):
    """First grid bracket (lo, hi] in (0, hmax] where ``crossed(values)`` holds, or None.

    The grid is searched window by window (one period each), so a long piece costs in
    proportion to its length; hmax itself is tested last.
    """
    if lead:
        hs = grid.h_lead[grid.h_lead < hmax]
        if hs.size:
            hit = np.nonzero(crossed(fun.lead(grid)[: hs.size]))[0]
            if hit.size:
                k = hit[0]
                return (hs[k - 1] if k else 0.0), hs[k]
    j = 0
    last = 0.0
    while j * grid.span < hmax:
        vals = fun.window(grid, j)
        hs = j * grid.span + grid.h_uni
        inside = hs < hmax
        hit = np.nonzero(crossed(vals) & inside)[0]
        if hit.size:
            k = hit[0]
            lo = hs[k - 1] if k else last
            return lo, hs[k]
        if inside.any():
            last = hs[inside][-1]
        j += 1
    if crossed(np.array([fun(hmax)]))[0]:
        return last, hmax
    return None


#: eigen-decompositions by matrix: a piece's matrix depends on (eps, p, xi1, xi2) (and kappa) but not on the
#: drive or its frequency, so a peak search over frequency decomposes each matrix once
_EIGEN = {}
_EIGEN_MAX = 256


_DGEEV = []


def floquet_radius(J):
    """The largest |multiplier| of a period map's Jacobian J (real, square): LAPACK's dgeev called directly, the
    eigenvalues numpy's eigvals would give without its checks and wrapping (a third of the time, once per steady
    state)."""
    if not _DGEEV:
        from scipy.linalg.lapack import dgeev

        _DGEEV.append(dgeev)
    wr, wi, _vl, _vr, info = _DGEEV[0](J, compute_vl=0, compute_vr=0)
    if info != 0:
        return float(np.max(np.abs(np.linalg.eigvals(J))))
    return max(math.hypot(a, b) for a, b in zip(wr.tolist(), wi.tolist(), strict=True))


def eigen(A):
    """(lambda, V, V^-1) of A, read-only, computed once per distinct matrix."""
    key = (A.shape, A.tobytes())
    got = _EIGEN.get(key)
    if got is None:
        lam, V = np.linalg.eig(A)
        got = (lam, V, np.linalg.inv(V))
        for arr in got:
            arr.setflags(write=False)
        if len(_EIGEN) >= _EIGEN_MAX:
            _EIGEN.clear()
        _EIGEN[key] = got
    return got


class LinearPiece:
    """x' = A x + bc cos(Omega t) + b0, solved exactly.

    ``A`` must be diagonalisable and invertible (true for both oscillators of Eq. 2 with
    positive stiffness and damping below critical).
    """

    def __init__(self, A, bc, b0, omega):
        self.A = np.asarray(A, dtype=float)
        n = self.A.shape[0]
        self.omega = omega
        self.X = np.linalg.solve(1j * omega * np.eye(n) - self.A, np.asarray(bc, dtype=complex))
        self.xs = -np.linalg.solve(self.A, np.asarray(b0, dtype=float))
        self.lam, self.V, self.Vinv = eigen(self.A)
        self.bc = np.asarray(bc, dtype=float)
        self.b0 = np.asarray(b0, dtype=float)
        self.search = None  # a SearchGrid, attached by the system that owns the piece

    def attach_grid(self, dt, n, lead):
        self.search = SearchGrid(self.lam, self.omega, dt, n, lead)
        return self

    def particular(self, t):
        """Periodic particular solution x_p(t), t scalar or array (rows: time)."""
        t = np.asarray(t, dtype=float)
        return (np.multiply.outer(np.exp(1j * self.omega * t), self.X)).real + self.xs

    def modal(self, t0, x0):
        """Modal coordinates of the homogeneous part at the start of the piece."""
        return self.Vinv @ (x0 - self.particular(t0))

    def state(self, t0, z0, h):
        """State at t0 + h from the modal start z0 (h scalar or array; rows: time)."""
        h = np.asarray(h, dtype=float)
        trans = (np.exp(np.multiply.outer(h, self.lam)) * z0) @ self.V.T
        return self.particular(t0 + h) + trans.real

    def functional(self, t0, z0, e, ec=0.0, e0=0.0):
        """Event function of h for g = e.x + ec cos(Omega t) + e0 along this piece."""
        e = np.asarray(e, dtype=float)
        G = complex(e @ self.X) + ec
        g0 = float(e @ self.xs) + e0
        a = (e @ self.V) * z0
        return _Exponentials(G, g0, a, self.lam, t0, self.omega)

    def flow_matrix(self, h):
        """State-transition matrix exp(A h) of the homogeneous part (for Jacobians)."""
        return ((self.V * np.exp(self.lam * h)) @ self.Vinv).real

    def field(self, x, t):
        """Right-hand side x' at (x, t)."""
        return self.A @ x + self.bc * math.cos(self.omega * t) + self.b0


def slip_piece(prm: SystemParams, s):
    """Slip with friction f_N = s (s = +1 when u' > y'), Eq. (2)."""
    e, c2 = prm.eps, prm.c2
    A = [[0, 1, 0, 0], [-1, -2 * prm.xi1, 0, 0], [0, 0, 0, 1], [0, 0, -prm.p / e, -c2 / e]]
    return LinearPiece(A, [0, prm.q, 0, 0], [0, -s, 0, s / e], prm.omega)


class StickPiece:
    """Stick with offset d = u - y frozen: (1+eps) u'' + 2 zeta u' + (1+p) u = q cos + p d (Eq. 3).

    Propagates (u, u') with a 2x2 :class:`LinearPiece` and reports full 4D states.
    """

    def __init__(self, prm: SystemParams):
        self.prm = prm
        m = 1.0 + prm.eps
        self.A2 = np.array([[0, 1], [-(1 + prm.p) / m, -2 * prm.zeta / m]])
        # 4D matrix of the stuck system in (u, u', y, y'), for the variational flow only
        c2, e = prm.c2, prm.eps
        row = np.array([-1.0, -2 * prm.xi1, -prm.p, -c2]) / m
        self.A4 = np.array([[0, 1, 0, 0], row, [0, 0, 0, 1], row])
        # required friction f = (eps (q cos - u) + p y)/(1+eps) + k_v u'  (from Eq. 2 in stick)
        self.k_v = c2 - 2 * prm.zeta * e / m
        self.f_state = np.array([-e / m, self.k_v, prm.p / m, 0.0])
        self.f_cos = e * prm.q / m

        self.base = LinearPiece(self.A2, [0, prm.q / m], [0, 0], prm.omega)
        # f in the reduced coordinates (u, u') for a given offset d: f = f2 . (u, u') - p d/(1+eps)
        self.f2 = np.array([(prm.p - e) / m, self.k_v])

    def piece(self, d):
        """The (u, u') piece for offset d: the static part moves to u = p d/(1 + p)."""
        piece = copy.copy(self.base)
        piece.xs = np.array([self.prm.p * d / (1.0 + self.prm.p), 0.0])
        piece.b0 = np.array([0.0, self.prm.p * d / (1.0 + self.prm.eps)])
        return piece

    def friction_functional(self, piece, t0, z0, d):
        """Event function h -> required friction along a stick piece."""
        m = 1.0 + self.prm.eps
        return piece.functional(t0, z0, self.f2, ec=self.f_cos, e0=-self.prm.p * d / m)

    def required_friction(self, x, t):
        """Friction the stuck damper must transmit to keep u' = y' (Eq. 2)."""
        return float(self.f_state @ x) + self.f_cos * math.cos(self.prm.omega * t)

    def field(self, x, t):
        m = 1.0 + self.prm.eps
        acc = (self.prm.q * math.cos(self.prm.omega * t) + float(self.A4[1] @ x) * m) / m
        return np.array([x[1], acc, x[3], acc])

    def flow_matrix(self, h):
        """Jacobian of a stick piece of length h in (u, u', y, y').

        u, u' depend on (u0, u0', d0 = u0 - y0) through the 2x2 flow and the static offset
        p d/(1 + p); y = u - d0 and y' = u'. The y0' column is zero: a perturbation of the
        relative velocity has been removed by the saltation matrix at the stick event.
        """
        phi = self.base.flow_matrix(h)
        g = (np.eye(2) - phi)[:, 0] * (self.prm.p / (1.0 + self.prm.p))
        J = np.zeros((4, 4))
        J[0:2, 0] = phi[:, 0] + g
        J[0:2, 1] = phi[:, 1]
        J[0:2, 2] = -g
        J[2] = J[0]
        J[2, 0] -= 1.0
        J[2, 2] += 1.0
        J[3] = J[1]
        return J
