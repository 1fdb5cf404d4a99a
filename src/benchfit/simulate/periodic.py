"""What the shooting solvers of the rigid (:mod:`benchfit.simulate.steady`) and the elastic contact
(:mod:`benchfit.simulate.jenkins_steady`) share: the steady state they return, and the fallback where Newton does
not converge, a time march from its last iterate to a small period-map residual (:func:`march`) and Newton's polish
from there (:func:`with_fallback`). For the rigid Coulomb contact and the Jenkins contact, both with viscous damping
on both masses, the difference of two motions under the same drive loses energy monotonically, so the periodic
steady state is unique and attracts every start: the march always ends on the orbit; it is only slower (the
residual falls by about exp(-zeta T) a period)."""

import math
from dataclasses import asdict, dataclass, replace

import numpy as np

FRICTION_LAW = "exact Coulomb (event-driven)"

#: the march hands over to Newton once the period map's residual is below this
MARCH_TOL = 1e-9
#: and gives up after this many periods (the residual falls by ~exp(-zeta T) a period: at xi1 = 1e-3 about
#: 3000 periods take it from 1e-2 to 1e-10)
MARCH_MAX_PERIODS = 20000
#: periods marched between residual checks
MARCH_BLOCK = 10
#: the march has stalled when its residual has not fallen below STALL_DROP times its value STALL_PERIODS earlier
#: (a settling motion's falls by exp(-zeta T) a period: by 0.74 over 300 periods at zeta T = 1e-3)
STALL_PERIODS = 300
STALL_DROP = 0.9


@dataclass(frozen=True)
class SteadyState:
    """One steady-state point at drive q and frequency Omega (nondimensional, Eq. 1).

    ``amplitude`` is the first harmonic of u at the drive frequency (what a DSA reads);
    ``peak`` is half the peak-to-peak of u (the stuck offset makes max|u| ambiguous).
    """

    q: float
    omega: float
    amplitude: float
    peak: float
    phase: float
    regime: str  # "stick", "partial slip", "full slip"
    slip_fraction: float
    events_per_period: int
    converged: bool
    residual: float
    iterations: int
    floquet_max: float
    friction_law: str = FRICTION_LAW
    message: str = ""
    state0: tuple = ()  # state at the section time, for continuation
    t_section: float = 0.0
    #: how it was found: "closed form", "newton" or "march + newton" (the fallback: a time march, then Newton)
    path: str = "newton"

    def to_dict(self):
        d = asdict(self)
        d["state0"] = list(self.state0)
        return d


def march(advance, x, t, period, tol=MARCH_TOL, max_periods=None):
    """Integrate forward from state ``x`` at time ``t`` until the period map's residual
    max|x(t + T) - x(t)| / max(1, max|x|) is at most ``tol``, ``max_periods`` have passed (default
    MARCH_MAX_PERIODS), or the residual has stalled (not fallen by STALL_DROP over STALL_PERIODS: the motion is
    not settling on an orbit of the drive's period, a subharmonic or quasi-periodic one); ``advance(t0, x, t1)``
    returns the exact state and time at t1. Returns (x, t, residual, periods, stalled), t reduced modulo the
    period (the drive's phase is all that matters)."""
    max_periods = MARCH_MAX_PERIODS if max_periods is None else max_periods
    x = np.asarray(x, dtype=float)
    periods, residual = 0, math.inf
    history = []  # (periods, residual) at each check
    while periods < max_periods:
        x1, t1 = advance(t, x, t + period)
        periods += 1
        residual = float(np.max(np.abs(x1 - x))) / max(1.0, float(np.max(np.abs(x1))))
        x, t = np.asarray(x1, dtype=float), float(t1) % period
        if residual <= tol:
            break
        history.append((periods, residual))
        back = [r for n, r in history if n <= periods - STALL_PERIODS]
        if back and residual > STALL_DROP * back[-1]:
            return x, t, residual, periods, True
        x, t1 = advance(t, x, t + MARCH_BLOCK * period)
        x, t = np.asarray(x, dtype=float), float(t1) % period
        periods += MARCH_BLOCK
    return x, t, residual, periods, False


#: the polish is tried as the march's residual falls below each of these (a few Newton iterations each, and from
#: Aitken's extrapolation of the march): Newton converges from well before the march would settle by itself
POLISH_AT = (1e-4, 1e-6, 1e-8)
#: Newton iterations of an early polish
POLISH_ITER = 8


def _aitken(advance, x, t, period):
    """Two more periods of the march and the geometric tail of its slowest decay summed (Aitken's extrapolation,
    one real Floquet multiplier rho): (the marched state, its time, the extrapolated state or None)."""
    x1, t1 = advance(t, x, t + period)
    x2, t2 = advance(t1, x1, t1 + period)
    d1, d2 = np.asarray(x1) - np.asarray(x), np.asarray(x2) - np.asarray(x1)
    norm = float(d1 @ d1)
    rho = float(d2 @ d1) / norm if norm > 0 else 0.0
    x2 = np.asarray(x2, dtype=float)
    return x2, float(t2) % period, (x2 + rho / (1.0 - rho) * d2 if 0.0 < rho < 1.0 else None)


def with_fallback(solve, advance, period, tol):
    """``solve(None, None)`` (Newton from the caller's start, a :class:`SteadyState`), and where it does not
    converge the time march from its last iterate (:func:`march`), with a Newton polish ``solve(x, t, iters)``
    tried as the march's residual falls below each of POLISH_AT (and from Aitken's extrapolation there) and
    once it has settled below MARCH_TOL: the steady state, its ``path`` saying which way it was found; when the
    march stalls (no orbit of the drive's period attracts it), runs out of periods, or settles on an orbit
    Newton's checks still reject (a Floquet multiplier of 1), ``converged=False`` with the reasons."""
    first = solve(None, None)
    if first.converged or not first.state0:
        return first
    x, t, periods, polished = first.state0, first.t_section, 0, first
    final = min(MARCH_TOL, 10 * tol)
    for target in (*POLISH_AT, final):
        level = max(target, final)
        x, t, residual, n, stalled = march(advance, x, t, period, level, max_periods=MARCH_MAX_PERIODS - periods)
        periods += n
        if not (residual <= level):
            why = ("stalled: the motion does not settle on an orbit of the drive's period" if stalled else
                   "did not settle")
            return replace(first, message=f"{first.message}; the time march from its last iterate {why} "
                                           f"(residual {residual:.2e} after {periods} periods)")
        settled = residual <= final
        polished = solve(x, t, None if settled else POLISH_ITER)
        if not polished.converged and not settled:
            x, t, guess = _aitken(advance, x, t, period)
            periods += 2
            if guess is not None:
                tried = solve(guess, t, POLISH_ITER)
                polished = tried if tried.converged else polished
        if polished.converged:
            note = (f"Newton from the start: {first.message}; then {periods} periods of time march to residual "
                    f"{residual:.1e} and Newton from there")
            return replace(polished, path="march + newton", iterations=first.iterations + polished.iterations,
                           message=note)
        if settled:
            break
    return replace(polished, message=f"Newton from the start: {first.message}; then {periods} periods of time "
                                     f"march; Newton's polish: {polished.message}")
