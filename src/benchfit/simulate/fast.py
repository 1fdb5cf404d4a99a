"""The event-driven 1D propagation of :mod:`benchfit.simulate.oned`, compiled with numba.

It reads a :class:`~benchfit.simulate.oned.System1D`'s public pieces (``stick``, ``slip``, ``prm``)
and imports nothing of the reference loop; :mod:`benchfit.simulate.backend` dispatches.

Same pieces, same closed-form event functions, same search grid and the same safeguarded
Newton refinement, in one compiled loop; :mod:`benchfit.simulate.oned` stays the readable
reference, and the tests check that both give the same trajectory to rounding.
``propagate_fast`` returns an :class:`~benchfit.simulate.oned.Propagation` like the reference.
"""

import math
from typing import NamedTuple

import numpy as np

from benchfit.errors import ComputationError
from benchfit.simulate.trajectory import GRID_PER_PERIOD, STICK, Propagation, Segment

try:
    import numba
except ImportError:  # pragma: no cover - numba is a dependency; this keeps the reference path usable
    numba = None

if numba is not None:
    from benchfit.simulate import kernel_cache

    kernel_cache.configure(numba)  # before the kernels are decorated: a cache folder per version of the sources

MAX_SEGMENTS = 4096


def available():
    """numba is installed: the compiled kernel can run."""
    return numba is not None


def needs_compiling():
    """True when the kernel is compiled neither in this process nor in numba's on-disk cache (the first use
    after installation, a few seconds); False when unsure."""
    return kernel_needs_compiling(_kernel)


def kernel_needs_compiling(kernel):
    """The same question for any ``numba.njit(cache=True)`` function."""
    if numba is None or kernel.signatures:
        return False
    try:
        import os

        return not os.path.exists(kernel._cache._cache_file._index_path)
    except AttributeError:  # numba's internals moved: say nothing rather than guess
        return False


class KernelArrays(NamedTuple):
    """Everything the compiled kernel needs of a system, by name (index 0 stick, 1 slip +1, 2 slip -1)."""

    lam: np.ndarray  # (3, 4) eigenvalues of each piece
    V: np.ndarray  # (3, 4, 4) eigenvectors
    Vi: np.ndarray  # (3, 4, 4) their inverses
    X: np.ndarray  # (3, 4) modal amplitudes of the harmonic particular solution
    xs: np.ndarray  # (3, 4) static particular solution (the friction offset in slip)
    E_uni: np.ndarray  # (3, GRID_PER_PERIOD, 4) modal exponentials on the uniform search grid
    E_lead: np.ndarray  # (3, n_lead, 4) and on the geometric lead-in grid
    E_span: np.ndarray  # (3, 4) over one grid span
    W_uni: np.ndarray  # drive phasors on the uniform grid
    W_lead: np.ndarray  # and on the lead-in grid
    span: float  # the search grid's span
    h_uni: np.ndarray  # uniform grid steps
    h_lead: np.ndarray  # lead-in grid steps
    A_slip: np.ndarray  # (2, 4, 4) slip state matrices
    bc: np.ndarray  # drive column of the slip field
    b0: np.ndarray  # (2, 4) constant (friction) column of each slip field
    row: np.ndarray  # stick acceleration row
    f_state: np.ndarray  # friction needed to hold the stick, per state component
    f2: np.ndarray  # its modal form
    real: np.ndarray  # omega, period, p, 1 + eps, q, f_cos, eps


class SegmentLog(NamedTuple):
    """Preallocated per-segment output of the kernel (mode, start, duration, modal start, stick offset)."""

    mode: np.ndarray
    t0: np.ndarray
    h: np.ndarray
    z0: np.ndarray
    d: np.ndarray

    @classmethod
    def empty(cls, n):
        """A log of room for n segments."""
        return cls(mode=np.zeros(n, np.int64), t0=np.zeros(n), h=np.zeros(n), z0=np.zeros((n, 4), np.complex128),
                   d=np.zeros(n))


def _pack(system):
    """Arrays of the three pieces (0 stick, 1 slip +1, 2 slip -1) for the compiled kernel."""
    prm = system.prm
    st = system.stick
    base = st.base
    sp, sm = system.slip[1], system.slip[-1]
    lam = np.zeros((3, 4), np.complex128)
    V = np.zeros((3, 4, 4), np.complex128)
    Vi = np.zeros((3, 4, 4), np.complex128)
    X = np.zeros((3, 4), np.complex128)
    xs = np.zeros((3, 4))
    for k, pc in ((1, sp), (2, sm)):
        lam[k] = pc.lam
        V[k] = pc.V
        Vi[k] = pc.Vinv
        X[k] = pc.X
        xs[k] = pc.xs
    lam[0, :2] = base.lam
    V[0, :2, :2] = base.V
    Vi[0, :2, :2] = base.Vinv
    X[0, :2] = base.X
    grids = [base.search, sp.search, sm.search]
    n_lead = grids[1].h_lead.size
    E_uni = np.zeros((3, GRID_PER_PERIOD, 4), np.complex128)
    E_lead = np.zeros((3, n_lead, 4), np.complex128)
    E_span = np.zeros((3, 4), np.complex128)
    for k, g in enumerate(grids):
        n = g.E_uni.shape[1]
        E_uni[k, :, :n] = g.E_uni
        E_lead[k, :, :n] = g.E_lead
        E_span[k, :n] = g.E_span
    m = 1.0 + prm.eps
    A_slip = np.array([sp.A, sm.A])
    b0 = np.array([sp.b0, sm.b0])
    real = np.array([prm.omega, prm.period, prm.p, m, prm.q, st.f_cos, prm.eps])
    return KernelArrays(lam=lam, V=V, Vi=Vi, X=X, xs=xs, E_uni=E_uni, E_lead=E_lead, E_span=E_span,
                        W_uni=grids[1].W_uni, W_lead=grids[1].W_lead, span=grids[1].span, h_uni=grids[1].h_uni,
                        h_lead=grids[1].h_lead, A_slip=A_slip, bc=sp.bc, b0=b0, row=st.A4[1].copy(),
                        f_state=st.f_state, f2=st.f2, real=real)


if numba is not None:
    njit = numba.njit(cache=True, nogil=True)
    #: for a helper with one compiled caller: inlined into it, so that it is not compiled a second time on its own
    #: (compiling is the first run's cost)
    njit_inline = numba.njit(cache=True, nogil=True, inline="always")
else:  # pragma: no cover
    def njit(f):
        return f

    njit_inline = njit

#: plain booleans for one kernel calling another, as FLAGS[YES] and FLAGS[NO]: numba compiles a callee once more for
#: every combination of literal True / False it is passed (the elastic contact's loop four times, seconds each of the
#: first run), and once for these array elements
FLAGS = np.array([False, True])
NO, YES = 0, 1


@njit
def matmul(A, B):
    """A @ B for the kernels' 4x4 and 5x5 matrices, in loops: numba's @ calls BLAS, whose bindings and shape checks
    are seconds of compiling (the first run), and for matrices this small the loops are faster too."""
    n, m, q = A.shape[0], A.shape[1], B.shape[1]
    C = np.zeros((n, q))
    for i in range(n):
        for k in range(m):
            a = A[i, k]
            for j in range(q):
                C[i, j] += a * B[k, j]
    return C


@njit
def solve_small(A, b):
    """(x, regular): A x = b by Gaussian elimination with partial pivoting, for the Newton steps' small matrices
    (in loops, like :func:`matmul`); ``regular`` is False for an exactly zero pivot (a singular matrix), as LAPACK's
    LU reports it."""
    n = b.size
    M = A.copy()
    x = b.copy()
    for c in range(n):
        piv = c
        for r in range(c + 1, n):
            if abs(M[r, c]) > abs(M[piv, c]):
                piv = r
        if M[piv, c] == 0.0:
            return x, False
        if piv != c:
            for j in range(n):
                M[c, j], M[piv, j] = M[piv, j], M[c, j]
            x[c], x[piv] = x[piv], x[c]
        for r in range(c + 1, n):
            f = M[r, c] / M[c, c]
            if f != 0.0:
                for j in range(c, n):
                    M[r, j] -= f * M[c, j]
                x[r] -= f * x[c]
    for c in range(n - 1, -1, -1):
        acc = x[c]
        for j in range(c + 1, n):
            acc -= M[c, j] * x[j]
        x[c] = acc / M[c, c]
    return x, True


@njit
def drive_particular(lam, V, Vi, k, n, b1, omega):
    """Piece k's periodic response to a drive b1 cos(Omega t) on its second state (u'): (i Omega - A)^-1 b1 e_1
    = V (i Omega - Lambda)^-1 V^-1 b1 e_1, over its first n states (2 for the rigid contact's stick piece)."""
    X = np.zeros(4, np.complex128)
    for i in range(n):
        acc = 0.0j
        for j in range(n):
            acc += V[k, i, j] * Vi[k, j, 1] * b1 / (1j * omega - lam[k, j])
        X[i] = acc
    return X


@njit
def search_grid(lam, n_modes, omega, n_grid, lead):
    """The event search's tables for one frequency (both contacts): exp(lambda h) of every piece's modes on the
    uniform grid h = (1..n_grid) T / n_grid and on the lead-in ``lead`` (in grid steps), over one span, and the
    drive's phasors there. Returns (E_uni, E_lead, E_span, W_uni, W_lead, h_uni, h_lead, span).

    The uniform grid's exponentials are powers of one step's, exp(lambda dt)^i (their rounding grows like i ulp,
    under 1e-13 over the 256 steps, in tables that only bracket the events the kernel then refines: the orbits are
    the same to the bit): a third of the cost of an exponential each, once per steady state."""
    dt = 2.0 * math.pi / omega / n_grid
    h_uni = dt * np.arange(1, n_grid + 1)
    h_lead = lead * dt
    E_uni = np.zeros((lam.shape[0], n_grid, 4), np.complex128)
    E_lead = np.zeros((lam.shape[0], h_lead.size, 4), np.complex128)
    E_span = np.zeros((lam.shape[0], 4), np.complex128)
    for k in range(lam.shape[0]):
        for j in range(n_modes[k]):
            step = np.exp(dt * lam[k, j])
            e = 1.0 + 0.0j
            for i in range(n_grid):
                e = e * step
                E_uni[k, i, j] = e
            for i in range(h_lead.size):
                E_lead[k, i, j] = np.exp(h_lead[i] * lam[k, j])
            E_span[k, j] = np.exp(lam[k, j] * dt * n_grid)
    W_uni = np.empty(n_grid, np.complex128)
    w_step = np.exp(1j * omega * dt)
    w = 1.0 + 0.0j
    for i in range(n_grid):
        w = w * w_step
        W_uni[i] = w
    return E_uni, E_lead, E_span, W_uni, np.exp(1j * omega * h_lead), h_uni, h_lead, dt * n_grid


@njit
def _event_terms(mode, t0, z0, d, lam, V, X, xs, f2, real, e_slip):
    """G e^{i Omega t0}, g0 and a_k of the event function of a piece."""
    omega, p, m, f_cos = real[0], real[2], real[3], real[5]
    ph = np.exp(1j * omega * t0)
    a = np.zeros(4, np.complex128)
    if mode == 0:
        G = f2[0] * X[0, 0] + f2[1] * X[0, 1] + f_cos
        g0 = f2[0] * (p * d / (1.0 + p)) - p * d / m
        for k in range(2):
            a[k] = (f2[0] * V[0, 0, k] + f2[1] * V[0, 1, k]) * z0[k]
    else:
        G = 0.0j
        g0 = 0.0
        for i in range(4):
            G += e_slip[i] * X[mode, i]
            g0 += e_slip[i] * xs[mode, i]
        for k in range(4):
            acc = 0.0j
            for i in range(4):
                acc += e_slip[i] * V[mode, i, k]
            a[k] = acc * z0[k]
    return G * ph, g0, a


@njit
def _g(h, Gp, g0, a, lam, mode, omega):
    n = 2 if mode == 0 else 4
    w = Gp * np.exp(1j * omega * h)
    val = w.real + g0
    slope = (1j * omega * w).real
    for k in range(n):
        e = a[k] * np.exp(lam[mode, k] * h)
        val += e.real
        slope += (lam[mode, k] * e).real
    return val, slope


@njit
def _refine(lo, hi, target, Gp, g0, a, lam, mode, omega):
    flo = _g(lo, Gp, g0, a, lam, mode, omega)[0] - target
    fhi = _g(hi, Gp, g0, a, lam, mode, omega)[0] - target
    if flo == 0.0:
        return lo
    if fhi == 0.0 or flo * fhi > 0.0:
        return hi if abs(fhi) <= abs(flo) else lo
    x = lo - flo * (hi - lo) / (fhi - flo)
    for _ in range(60):
        fx, dfx = _g(x, Gp, g0, a, lam, mode, omega)
        fx -= target
        if fx == 0.0:
            return x
        if (fx < 0.0) == (flo < 0.0):
            lo = x
            flo = fx
        else:
            hi = x
        xn = x - fx / dfx if dfx != 0.0 else 0.5 * (lo + hi)
        if not (lo < xn < hi):
            xn = 0.5 * (lo + hi)
        if abs(xn - x) <= 1e-14 * (1.0 + abs(x)) or hi - lo <= 1e-14 * (1.0 + abs(x)):
            return xn
        x = xn
    return x


@njit
def _crossed(val, mode, s):
    if mode == 0:
        return abs(val) >= 1.0
    return val * s <= 0.0


@njit
def _search(mode, s, hmax, Gp, g0, a, lam, E_uni, E_lead, E_span, W_uni, W_lead, span, h_uni, h_lead, omega):
    """First bracket (found, lo, hi) where the event function crosses, on the tabulated grid."""
    n = 2 if mode == 0 else 4
    if mode != 0:
        for i in range(h_lead.size):
            h = h_lead[i]
            if h >= hmax:
                break
            val = (Gp * W_lead[i]).real + g0
            for k in range(n):
                val += (E_lead[mode, i, k] * a[k]).real
            if _crossed(val, mode, s):
                return True, (h_lead[i - 1] if i > 0 else 0.0), h
    j = 0
    last = 0.0
    aj = a.copy()
    gpj = Gp
    wspan = np.exp(1j * omega * span)
    while j * span < hmax:
        for i in range(h_uni.size):
            h = j * span + h_uni[i]
            if h >= hmax:
                break
            val = (gpj * W_uni[i]).real + g0
            for k in range(n):
                val += (E_uni[mode, i, k] * aj[k]).real
            if _crossed(val, mode, s):
                lo = (j * span + h_uni[i - 1]) if i > 0 else last
                return True, lo, h
            last = h
        for k in range(n):
            aj[k] *= E_span[mode, k]
        gpj *= wspan
        j += 1
    val = _g(hmax, Gp, g0, a, lam, mode, omega)[0]
    if _crossed(val, mode, s):
        return True, last, hmax
    return False, 0.0, hmax


@njit
def _state(mode, t0, z0, d, h, lam, V, X, xs, real, out):
    omega, p = real[0], real[2]
    ph = np.exp(1j * omega * (t0 + h))
    if mode == 0:
        for i in range(2):
            acc = (X[0, i] * ph).real
            for k in range(2):
                acc += (V[0, i, k] * z0[k] * np.exp(lam[0, k] * h)).real
            out[i] = acc
        out[0] += p * d / (1.0 + p)
        out[2] = out[0] - d
        out[3] = out[1]
    else:
        for i in range(4):
            acc = (X[mode, i] * ph).real + xs[mode, i]
            for k in range(4):
                acc += (V[mode, i, k] * z0[k] * np.exp(lam[mode, k] * h)).real
            out[i] = acc


@njit
def _modal(mode, t0, x, lam, Vi, X, xs, real):
    omega, p = real[0], real[2]
    ph = np.exp(1j * omega * t0)
    z = np.zeros(4, np.complex128)
    if mode == 0:
        d = x[0] - x[2]
        r0 = x[0] - (X[0, 0] * ph).real - p * d / (1.0 + p)
        r1 = x[1] - (X[0, 1] * ph).real
        for k in range(2):
            z[k] = Vi[0, k, 0] * r0 + Vi[0, k, 1] * r1
        return z, d
    r = np.zeros(4)
    for i in range(4):
        r[i] = x[i] - (X[mode, i] * ph).real - xs[mode, i]
    for k in range(4):
        acc = 0.0j
        for i in range(4):
            acc += Vi[mode, k, i] * r[i]
        z[k] = acc
    return z, 0.0


@njit
def _flow(mode, h, lam, V, Vi, p):
    J = np.zeros((4, 4))
    if mode == 0:
        phi = np.zeros((2, 2))
        for i in range(2):
            for j in range(2):
                acc = 0.0j
                for k in range(2):
                    acc += V[0, i, k] * np.exp(lam[0, k] * h) * Vi[0, k, j]
                phi[i, j] = acc.real
        g0 = (1.0 - phi[0, 0]) * p / (1.0 + p)
        g1 = (0.0 - phi[1, 0]) * p / (1.0 + p)
        J[0, 0] = phi[0, 0] + g0
        J[1, 0] = phi[1, 0] + g1
        J[0, 1] = phi[0, 1]
        J[1, 1] = phi[1, 1]
        J[0, 2] = -g0
        J[1, 2] = -g1
        for j in range(4):
            J[2, j] = J[0, j]
            J[3, j] = J[1, j]
        J[2, 0] -= 1.0
        J[2, 2] += 1.0
        return J
    for i in range(4):
        for j in range(4):
            acc = 0.0j
            for k in range(4):
                acc += V[mode, i, k] * np.exp(lam[mode, k] * h) * Vi[mode, k, j]
            J[i, j] = acc.real
    return J


@njit
def _field(mode, x, t, A_slip, bc, b0, row, real):
    omega, m, q = real[0], real[3], real[4]
    c = math.cos(omega * t)
    f = np.zeros(4)
    if mode == 0:
        acc = q * c / m
        for i in range(4):
            acc += row[i] * x[i]
        f[0] = x[1]
        f[1] = acc
        f[2] = x[3]
        f[3] = acc
        return f
    k = 0 if mode == 1 else 1
    for i in range(4):
        acc = bc[i] * c + b0[k, i]
        for j in range(4):
            acc += A_slip[k, i, j] * x[j]
        f[i] = acc
    return f


@njit
def _kernel(t0, x0, mode0, t_end, want_jac, k, log):
    """Propagate from (t0, x0) in mode0 to t_end with the arrays ``k`` (:class:`KernelArrays`), writing
    each segment into ``log`` (:class:`SegmentLog`)."""
    lam, V, Vi, X, xs = k.lam, k.V, k.Vi, k.X, k.xs
    E_uni, E_lead, E_span, W_uni, W_lead, span, h_uni, h_lead = (k.E_uni, k.E_lead, k.E_span, k.W_uni, k.W_lead,
                                                                  k.span, k.h_uni, k.h_lead)
    A_slip, bc, b0, row, f_state, f2, real = k.A_slip, k.bc, k.b0, k.row, k.f_state, k.f2, k.real
    seg_mode, seg_t0, seg_h, seg_z0, seg_d = log.mode, log.t0, log.h, log.z0, log.d
    omega, p, f_cos = real[0], real[2], real[5]
    e_slip = np.array([0.0, 1.0, 0.0, -1.0])
    x = x0.copy()
    t = t0
    mode = mode0  # 0 stick, 1 slip +1, 2 slip -1
    if mode == 0:
        x[3] = x[1]
    J = np.eye(4)
    nseg = 0
    nev = 0
    xn = np.zeros(4)
    while t < t_end:
        if nseg >= seg_mode.size:
            return x, mode, t, J, nseg, nev, False
        z0, d = _modal(mode, t, x, lam, Vi, X, xs, real)
        s = 1.0 if mode == 1 else -1.0
        Gp, g0, a = _event_terms(mode, t, z0, d, lam, V, X, xs, f2, real, e_slip)
        hmax = t_end - t
        found, lo, hi = _search(mode, s, hmax, Gp, g0, a, lam, E_uni, E_lead, E_span, W_uni, W_lead, span, h_uni,
                                h_lead, omega)
        h = hmax
        sign = 0.0
        if found:
            if mode == 0:
                sign = 1.0 if _g(hi, Gp, g0, a, lam, mode, omega)[0] > 0 else -1.0
                if lo == 0.0 and abs(_g(0.0, Gp, g0, a, lam, mode, omega)[0]) >= 1.0:
                    h = 0.0
                else:
                    h = _refine(lo, hi, sign, Gp, g0, a, lam, mode, omega)
            else:
                if lo == 0.0:
                    lo = hi * 1e-3
                    while lo > 1e-14 and _g(lo, Gp, g0, a, lam, mode, omega)[0] * s <= 0.0:
                        lo *= 1e-3
                    if _g(lo, Gp, g0, a, lam, mode, omega)[0] * s <= 0.0:
                        h = 0.0
                    else:
                        h = _refine(lo, hi, 0.0, Gp, g0, a, lam, mode, omega)
                else:
                    h = _refine(lo, hi, 0.0, Gp, g0, a, lam, mode, omega)
        seg_mode[nseg] = mode
        seg_t0[nseg] = t
        seg_h[nseg] = h
        for k in range(4):
            seg_z0[nseg, k] = z0[k]
        seg_d[nseg] = d
        nseg += 1
        _state(mode, t, z0, d, h, lam, V, X, xs, real, xn)
        if want_jac:
            J = matmul(_flow(mode, h, lam, V, Vi, p), J)
        if not found:
            x = xn.copy()
            t = t_end
            break
        nev += 1
        t_new = t + h
        if mode == 0:
            new_mode = 1 if sign > 0 else 2
        else:
            xn[3] = xn[1]
            f = f_cos * math.cos(omega * t_new)
            for i in range(4):
                f += f_state[i] * xn[i]
            new_mode = 0 if abs(f) <= 1.0 else (1 if f > 0 else 2)
            if want_jac:
                fm = _field(mode, xn, t_new, A_slip, bc, b0, row, real)
                fp = _field(new_mode, xn, t_new, A_slip, bc, b0, row, real)
                den = fm[1] - fm[3]
                if den != 0.0:
                    S = np.eye(4)
                    for i in range(4):
                        S[i, 1] += (fp[i] - fm[i]) / den
                        S[i, 3] -= (fp[i] - fm[i]) / den
                    J = matmul(S, J)
        x = xn.copy()
        t = t_new
        mode = new_mode
    return x, mode, t, J, nseg, nev, True


_PACKS = {}


def _arrays(system):
    """The kernel's arrays of ``system``, packed once (the last system's are kept)."""
    key = id(system)
    pack = _PACKS.get(key)
    if pack is None or pack[0] is not system:
        pack = (system, _pack(system))
        _PACKS.clear()
        _PACKS[key] = pack
    return pack[1]


def propagate_fast(system, t0, x0, t_end, mode=None, jacobian=False, max_segments=MAX_SEGMENTS,
                   segments=True):
    """Compiled counterpart of :meth:`System1D.propagate` (same arguments, same result type).

    ``segments=False`` skips building the segment list (the period map needs only x and J).
    """
    arrays = _arrays(system)
    x0 = np.array(x0, dtype=float)
    if mode is None:
        mode = system.initial_mode(x0, t0)
    m0 = 0 if mode == STICK else (1 if mode > 0 else 2)
    log = SegmentLog.empty(max_segments)
    seg_mode, seg_t0, seg_h, seg_z0, seg_d = log
    x, m, t, J, nseg, nev, ok = _kernel(float(t0), x0, m0, float(t_end), bool(jacobian), arrays, log)
    if not ok:
        raise ComputationError(f"more than {max_segments} stick-slip segments before t = {t_end}")
    out = []
    for i in range(nseg if segments else 0):
        md = int(seg_mode[i])
        if md == 0:
            piece = system.stick.piece(float(seg_d[i]))
            out.append(Segment(STICK, float(seg_t0[i]), float(seg_h[i]), piece, seg_z0[i, :2].copy(),
                               float(seg_d[i])))
        else:
            s = 1 if md == 1 else -1
            out.append(Segment(s, float(seg_t0[i]), float(seg_h[i]), system.slip[s], seg_z0[i].copy()))
    mode_out = STICK if m == 0 else (1 if m == 1 else -1)
    return Propagation(x=x, mode=mode_out, t=t, segments=out, jacobian=J if jacobian else None, n_events=nev)


__all__ = ["available", "propagate_fast"]
