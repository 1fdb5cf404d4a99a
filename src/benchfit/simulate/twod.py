"""The 2D system (Eq. 11): drives q sin(Omega t), (q - dq) cos(Omega t) in quadrature.

Coordinates: inner conductor (v, u), reinforcing tube (x, y), as in the paper. In slip the
friction acts along the relative velocity (|f_N| = 1, Eq. 14), which is nonlinear, so
transients are integrated with an adaptive 8th-order Runge-Kutta (DOP853) at tight
tolerance, with the stick-slip events located by the integrator's event search:

- stick -> slip when the required friction reaches |f| = 1;
- slip -> stick when |relative velocity| falls to zero (an event on |w_rel| itself, whose
  square would have a double root), then stick if the friction needed is within 1.

For equal drives the steady state is a circle rotating at the drive frequency; in the
co-rotating frame it is a fixed point, solved in closed form by :func:`circular_steady_state`.
"""

import math
from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp

from benchfit.errors import ComputationError

FRICTION_LAW_2D = "exact Coulomb (adaptive DOP853 with events)"


@dataclass(frozen=True)
class CircularSteadyState:
    """Steady circular motion at drive q and frequency omega (complex amplitudes u + i v)."""

    q: float
    omega: float
    amplitude: float  # |a|, radius of the inner-conductor circle
    tube_amplitude: float
    friction: complex  # f_N / e^{i Omega t}; |friction| = 1 in slip
    regime: str  # "stick" or "full slip"
    a: complex
    b: complex
    friction_law: str = "closed form in the co-rotating frame"


ELASTIC_LAW = "closed form in the co-rotating frame, elastic (Jenkins) contact"


def _receptances(eps, p, xi1, xi2, omega):
    c2 = 2.0 * xi2 * math.sqrt(eps * p)
    h1 = 1.0 / complex(1.0 - omega**2, 2.0 * xi1 * omega)
    h2 = 1.0 / complex(p - eps * omega**2, c2 * omega)
    return h1, h2


def circular_steady_state(eps, p, xi1, xi2, q, omega, branch="low", kappa_contact=None):
    """Steady circular orbit for equal drives in quadrature (Eq. 11, Eqs. 12-16).

    With Z = u + i v = a e^{i Omega t} and Y = y + i x = b e^{i Omega t}: stick when the
    stuck circle needs |f| <= 1; else full slip with f = i(a - b)/|a - b|, where
    rho = |a - b| solves |H1 + H2 - i rho| = |H1| q. Where two slip circles exist,
    ``branch`` picks the smaller ("low") or larger ("high") one.

    ``kappa_contact`` (kt / k1): an elastic contact, f = kappa (w - z) with w = a - b. Stuck, the 2-DOF
    circle of :mod:`benchfit.model.elastic` while |f| <= 1. Slipping, the slider circles with z = Z e^{i Omega t}
    and f = i Z / |Z| (along its velocity), so w = f (1/kappa - i |Z|) and, with w = H1 q - (H1 + H2) f,
    f = H1 q / (H1 + H2 + 1/kappa - i |Z|): the rigid solution with H1 + H2 shifted by 1/kappa, |Z| in the
    place of rho (exact; kappa -> infinity is the rigid circle).
    """
    h1, h2 = _receptances(eps, p, xi1, xi2, omega)
    c2 = 2.0 * xi2 * math.sqrt(eps * p)
    elastic = kappa_contact is not None and math.isfinite(kappa_contact)
    if elastic:
        from benchfit.model.elastic import stuck_amplitudes

        a_st, b_st, f_stick = (complex(np.asarray(v).ravel()[0])
                               for v in stuck_amplitudes(q, omega, eps, p, xi1, xi2, kappa_contact))
        if abs(f_stick) <= 1.0:
            return CircularSteadyState(q, omega, abs(a_st), abs(b_st), f_stick, "stick", a_st, b_st,
                                       friction_law=ELASTIC_LAW)
    else:
        stuck = q / complex((1 + p) - (1 + eps) * omega**2, 2 * (xi1 + xi2 * math.sqrt(eps * p)) * omega)
        f_stick = stuck * complex(p - eps * omega**2, c2 * omega)
        if abs(f_stick) <= 1.0:
            return CircularSteadyState(q, omega, abs(stuck), abs(stuck), f_stick, "stick", stuck, stuck)
    s = h1 + h2 + (1.0 / kappa_contact if elastic else 0.0)
    disc = (abs(h1) * q) ** 2 - s.real**2
    if disc < 0:
        return None
    roots = [r for r in (s.imag - math.sqrt(disc), s.imag + math.sqrt(disc)) if r > 0]
    if not roots:
        return None
    sols = []
    for rho in roots:
        phi = h1 * q / (s - 1j * rho)
        a = h1 * (q - phi)
        b = h2 * phi
        sols.append(CircularSteadyState(q, omega, abs(a), abs(b), phi, "full slip", a, b,
                                        **({"friction_law": ELASTIC_LAW} if elastic else {})))
    sols.sort(key=lambda c: c.amplitude)
    return sols[0] if branch == "low" else sols[-1]


def circular_peak(eps, p, xi1, xi2, q, omega_lo=0.9, omega_hi=1.4, n=4001, branch="low", kappa_contact=None):
    """Largest circular response over frequency (grid, then parabolic refinement)."""
    oms = np.linspace(omega_lo, omega_hi, n)
    kc = {"kappa_contact": kappa_contact}
    amps = np.array([
        (c.amplitude if (c := circular_steady_state(eps, p, xi1, xi2, q, om, branch, **kc)) else 0.0)
        for om in oms
    ])
    k = int(np.argmax(amps))
    if 0 < k < n - 1:
        y0, y1, y2 = amps[k - 1], amps[k], amps[k + 1]
        den = y0 - 2 * y1 + y2
        shift = 0.5 * (y0 - y2) / den if den != 0 else 0.0
        om = oms[k] + shift * (oms[1] - oms[0])
        best = circular_steady_state(eps, p, xi1, xi2, q, om, branch, **kc)
        if best is not None and best.amplitude >= y1:
            return best
    return circular_steady_state(eps, p, xi1, xi2, q, oms[k], branch, **kc)


@dataclass
class Transient2D:
    """Time series of a 2D run: t, inner conductor (v, u), tube (x, y), friction (fx, fy)."""

    t: np.ndarray
    v: np.ndarray
    u: np.ndarray
    x: np.ndarray
    y: np.ndarray
    fx: np.ndarray
    fy: np.ndarray
    slipping: np.ndarray
    n_events: int
    friction_law: str = FRICTION_LAW_2D


class System2D:
    """Eq. (11) with drives (q sin, (q - dq) cos); state (v, u, x, y, v', u', x', y')."""

    def __init__(self, eps, p, xi1, xi2, q, omega, dq=0.0):
        self.eps, self.p, self.xi1, self.xi2 = eps, p, xi1, xi2
        self.q, self.omega, self.dq = q, omega, dq
        self.c2 = 2.0 * xi2 * math.sqrt(eps * p)
        self.m = 1.0 + eps

    def drive(self, t):
        return np.array([self.q * math.sin(self.omega * t), (self.q - self.dq) * math.cos(self.omega * t)])

    def required_friction(self, z, t):
        """Friction vector that keeps the stuck masses together (Eq. 11 with equal accelerations)."""
        r1, w1, r2, w2 = z[0:2], z[4:6], z[2:4], z[6:8]
        acc = (self.drive(t) - 2 * self.xi1 * w1 - r1 - self.c2 * w2 - self.p * r2) / self.m
        return self.eps * acc + self.c2 * w2 + self.p * r2

    def rhs_slip(self, t, z):
        r1, r2, w1, w2 = z[0:2], z[2:4], z[4:6], z[6:8]
        rel = w1 - w2
        n = math.hypot(rel[0], rel[1])
        f = rel / n if n > 0 else np.zeros(2)
        a1 = self.drive(t) - 2 * self.xi1 * w1 - r1 - f
        a2 = (f - self.c2 * w2 - self.p * r2) / self.eps
        return np.concatenate([w1, w2, a1, a2])

    def rhs_stick(self, t, z):
        r1, r2, w1, w2 = z[0:2], z[2:4], z[4:6], z[6:8]
        acc = (self.drive(t) - 2 * self.xi1 * w1 - r1 - self.c2 * w2 - self.p * r2) / self.m
        return np.concatenate([w1, w2, acc, acc])

    def simulate(self, t_end, z0=None, t0=0.0, points_per_period=64, rtol=1e-10, atol=1e-12,
                 max_events=100_000):
        """Integrate from (t0, z0) (rest by default) to t_end with exact stick-slip switching."""
        z = np.zeros(8) if z0 is None else np.array(z0, dtype=float)
        t = t0
        period = 2 * math.pi / self.omega
        rel = z[4:6] - z[6:8]
        slipping = math.hypot(*rel) > 0 or np.linalg.norm(self.required_friction(z, t)) > 1.0
        out_t, out_z, out_s = [], [], []
        n_events = 0
        scale = 1e-12

        def slip_stop(tt, zz):
            rel = zz[4:6] - zz[6:8]
            return math.hypot(rel[0], rel[1]) - scale * (1.0 + math.hypot(zz[4], zz[5]))

        slip_stop.terminal, slip_stop.direction = True, -1

        def stick_break(tt, zz):
            return float(np.linalg.norm(self.required_friction(zz, tt))) - 1.0

        stick_break.terminal, stick_break.direction = True, 1

        while t < t_end and n_events < max_events:
            n = max(2, int(points_per_period * (t_end - t) / period) + 1)
            t_eval = np.linspace(t, t_end, n)
            if slipping:
                sol = solve_ivp(self.rhs_slip, (t, t_end), z, method="DOP853", rtol=rtol, atol=atol,
                                events=slip_stop, t_eval=t_eval, dense_output=False)
            else:
                sol = solve_ivp(self.rhs_stick, (t, t_end), z, method="DOP853", rtol=rtol, atol=atol,
                                events=stick_break, t_eval=t_eval)
            out_t.append(sol.t)
            out_z.append(sol.y.T)
            out_s.append(np.full(sol.t.size, slipping))
            if sol.status == 1:  # an event ended the piece
                t = float(sol.t_events[0][0])
                z = sol.y_events[0][0].copy()
                n_events += 1
                if slipping:
                    z[6:8] = z[4:6]
                    slipping = float(np.linalg.norm(self.required_friction(z, t))) > 1.0
                    if slipping:  # cannot hold: nudge past the stop in the direction friction drives
                        f = self.required_friction(z, t)
                        z[4:6] += 1e-9 * f / np.linalg.norm(f)
                else:
                    slipping = True
            else:
                t = t_end
                z = sol.y[:, -1]
        tt = np.concatenate(out_t)
        zz = np.concatenate(out_z)
        ss = np.concatenate(out_s)
        f = np.array([self._friction(zi, ti, si) for zi, ti, si in zip(zz, tt, ss, strict=True)])
        return Transient2D(t=tt, v=zz[:, 0], u=zz[:, 1], x=zz[:, 2], y=zz[:, 3], fx=f[:, 0],
                           fy=f[:, 1], slipping=ss, n_events=n_events), z

    def _friction(self, z, t, slipping):
        if not slipping:
            return self.required_friction(z, t)
        rel = z[4:6] - z[6:8]
        n = math.hypot(rel[0], rel[1])
        return rel / n if n > 0 else np.zeros(2)


def circular_initial_state(sol: CircularSteadyState):
    """The state (v, u, x, y, v', u', x', y') at t = 0 of a closed-form circular orbit."""
    a, b, om = sol.a, sol.b, sol.omega
    da, db = 1j * om * a, 1j * om * b
    # Z = u + i v, Y = y + i x
    return np.array([a.imag, a.real, b.imag, b.real, da.imag, da.real, db.imag, db.real])


@dataclass(frozen=True)
class EllipticalPath:
    """Steady path of the inner conductor under unequal drives (q sin, (q - dq) cos) (Fig. 8)."""

    q: float
    dq: float
    omega: float
    u_extent: float  # half the peak-to-peak of u over the last period
    v_extent: float
    u_extent_analytic: float  # |A - dA e^{i theta}| from Eqs. 16, 22, 23
    v_extent_analytic: float
    da: float
    t: np.ndarray
    u: np.ndarray
    v: np.ndarray
    periods: int
    friction_law: str = FRICTION_LAW_2D


def elliptical_path(eps, p, xi1, xi2, q, dq, omega=None, periods=60, rtol=1e-8, method="sampled"):
    """Integrate the elliptical drive from the circular orbit and measure the path's extents.

    ``method``: "sampled" (default) runs :func:`benchfit.simulate.forced2d.simulate_forced_2d` on the drive sampled
    400 times a period (the hold's interpolation error ~2e-5; ~70 times faster); "dop853" integrates the continuous
    drive with :class:`System2D` (the reference; ``rtol`` is its tolerance). Both read the extents from 400 points a
    period (64 would read them 1e-3 short).

    The analytic path is the circle of Eq. (16) (here its exact radius from the co-rotating
    solution) plus the linear motion of Eqs. (22)-(23): u-extent |A - dA e^{i theta}|, v-extent A
    (the drive on u is q - dq, so dA enters with a minus sign).
    """
    from benchfit.model import ellipse_amplitude, ellipse_phase, stuck_resonance

    if method not in ("sampled", "dop853"):
        raise ValueError(f"method must be 'sampled' or 'dop853', got {method!r}")
    omega = stuck_resonance(eps, p) if omega is None else omega
    circ = circular_steady_state(eps, p, xi1, xi2, q, omega)
    if circ is None:
        raise ComputationError(f"no circular orbit at q = {q}, omega = {omega}")
    period = 2 * math.pi / omega
    z0 = circular_initial_state(circ)
    if method == "dop853":
        system = System2D(eps, p, xi1, xi2, q, omega, dq=dq)
        tr, _ = system.simulate(periods * period, z0=z0, points_per_period=400, rtol=rtol, atol=1e-3 * rtol)
        t, u, v = tr.t, tr.u, tr.v
        law = FRICTION_LAW_2D
    else:
        from benchfit.simulate.forced2d import FRICTION_LAW, simulate_forced_2d

        n = 400
        t = period / n * np.arange(periods * n + 1)
        # this module's state is (v, u, x, y, ...) with the drive (q sin, (q - dq) cos) on (v, u)
        r = simulate_forced_2d(eps, p, xi1, xi2, np.c_[(q - dq) * np.cos(omega * t), q * np.sin(omega * t)],
                               period / n, x0=z0[[1, 0, 3, 2, 5, 4, 7, 6]])
        u, v = r.u, r.v
        law = FRICTION_LAW
    last = t >= (periods - 1) * period - 1e-9 * period
    u, v = u[last], v[last]
    da = float(ellipse_amplitude(dq, eps, p, xi1, xi2))
    theta = float(ellipse_phase(eps, p, xi1, xi2))
    a = circ.amplitude
    return EllipticalPath(q=q, dq=dq, omega=omega, u_extent=0.5 * float(u.max() - u.min()),
                          v_extent=0.5 * float(v.max() - v.min()),
                          u_extent_analytic=abs(a - da * complex(math.cos(theta), math.sin(theta))),
                          v_extent_analytic=a, da=da, t=t[last], u=u, v=v, periods=periods, friction_law=law)
