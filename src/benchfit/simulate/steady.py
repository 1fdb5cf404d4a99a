"""Periodic steady states of the 1D system by shooting (Newton on the period map).

Brute-force settling at xi1 ~ 1e-3 needs ~1000 periods; Newton on z(T) = z(0), with the
exact Jacobian of the period map (flows times saltation matrices), needs a few.

Convergence criterion: the periodicity residual max|z(T) - z(0)| is below
``tol * max(1, max|z|)`` (default tol 1e-10). A claimed orbit is then checked twice:
its Floquet multipliers (eigenvalues of the period map's Jacobian) must lie inside the
unit circle (a stable, hence physical, orbit), and re-propagating it over
``verify_periods`` more periods must keep the residual below ``100 * tol``. A point that
fails either is returned with ``converged=False`` and a message, never as a number to trust.

Where Newton does not converge (a step across a grazing stick-slip event, a basin Newton's damping cannot leave),
the fallback (:mod:`benchfit.simulate.periodic`) marches the exact event-driven solver forward from Newton's last
iterate until the period map's residual is small, then polishes with Newton from there. For the rigid Coulomb
contact and the Jenkins contact, both with viscous damping on both masses, the difference of two motions under
the same drive loses energy monotonically, so the periodic steady state is unique and attracts every start: the
march always ends on the orbit; it is only slower (the residual falls by about exp(-zeta T) a period).
``SteadyState.path`` says which way the orbit was found.

The stick regime has a closed form: when the stuck periodic solution (Eq. 3) needs less
friction than mu N over the whole cycle it *is* the steady state, and no integration is done.
"""

import math

import numpy as np

from benchfit.model.validation import check_nonnegative, check_params, check_positive
from benchfit.simulate import backend, jenkins_steady
from benchfit.simulate.oned import System1D, first_harmonic, sample
from benchfit.simulate.periodic import FRICTION_LAW, SteadyState, with_fallback  # noqa: F401 (FRICTION_LAW: the rigid solver's law)
from benchfit.simulate.pieces import StickPiece, SystemParams, floquet_radius
from benchfit.simulate.trajectory import STICK


def stick_steady_state(prm: SystemParams, stuck=None):
    """The closed-form stuck steady state (Eq. 3), or None when it would need more than mu N. ``stuck``: the
    stuck (u, u') amplitudes X and the friction amplitude they need, when already computed (the compiled
    backend's :func:`benchfit.simulate.fast_steady.stuck`)."""
    if stuck is None:
        st = StickPiece(prm)
        piece = st.piece(0.0)
        # the required friction is a pure sinusoid: its amplitude is |G|
        stuck = piece.X, abs(st.friction_functional(piece, 0.0, np.zeros(2, dtype=complex), 0.0).G)
    X2, f_amp = stuck
    if f_amp > 1.0:
        return None
    X = complex(X2[0])
    amp = abs(X)
    return SteadyState(
        q=prm.q, omega=prm.omega, amplitude=amp, peak=amp, phase=math.atan2(X.imag, X.real),
        regime="stick", slip_fraction=0.0, events_per_period=0, converged=True, residual=0.0,
        iterations=0, floquet_max=math.exp(-prm.zeta / (1 + prm.eps) * prm.period),
        message=f"closed form (required friction {f_amp:.4g} of mu N)",
        state0=_stuck_state(np.asarray(X2).real), t_section=0.0, path="closed form",
    )


def _stuck_state(x2):
    """Full state (u, u', y, y') of the stuck motion with zero offset."""
    u, v = (float(c) for c in x2)
    return (u, v, u, v)


def _initial_state(system: System1D, amplitude_guess):
    """The stuck periodic state at t = 0, scaled to a guessed amplitude."""
    piece = system.stick.piece(0.0)
    x2 = piece.particular(0.0)
    scale = min(1.0, amplitude_guess / abs(piece.X[0])) if amplitude_guess else 1.0
    u, v = x2 * scale
    return np.array([u, v, u, v])


def _mid_slip_time(segments, t0, period):
    """A section time inside the longest slip segment (so the section state is 4D-free)."""
    best = None
    for seg in segments:
        if seg.mode != STICK and seg.h > 0 and (best is None or seg.h > best.h):
            best = seg
    if best is None:
        return None
    return best.t0 + 0.5 * best.h


def _regime(slip_time, n_stick):
    if slip_time == 0.0:
        return "stick"
    return "full slip" if n_stick == 0 else "partial slip"


def _summarise(prm, segments, t_section, period):
    C = first_harmonic(segments, prm.omega, t_section, period)
    _, xs = sample(segments, 256, period)
    peak = 0.5 * (xs[:, 0].max() - xs[:, 0].min())
    slip_time = sum(s.h for s in segments if s.mode != STICK)
    n_stick = sum(1 for s in segments if s.mode == STICK and s.h > 0)
    frac = slip_time / period
    regime = _regime(slip_time, n_stick)
    # first harmonic of u relative to cos(Omega t): u ~ Re(C e^{i Omega t})
    return abs(C), math.atan2(C.imag, C.real), float(peak), regime, frac


def _start(system, x0, t_section, amplitude_guess, settle_periods):
    """The section state and time Newton starts from (the reference; compiled:
    :func:`benchfit.simulate.fast_steady._prepare`): a cold start (``x0`` None) is the stuck solution scaled to
    ``amplitude_guess``, settled for settle_periods - 1 periods; then, from a cold start or a stuck section state,
    the section moves into the longest slip of the next period, so that the section state is unconstrained."""
    period = system.prm.period
    if x0 is None:
        x = _initial_state(system, amplitude_guess)
        t_section = 0.0
        if settle_periods > 1:
            run = backend.propagate(system, 0.0, x, (settle_periods - 1) * period, segments=False)
            x, t_section = run.x, run.t
    else:
        x = np.array(x0, dtype=float)
    if x0 is None or abs(x[1] - x[3]) < 1e-9 * max(1.0, float(np.max(np.abs(x)))):
        probe = backend.propagate(system, t_section, x, t_section + period)
        ts = _mid_slip_time(probe.segments, t_section, period)
        if ts is not None:
            head = backend.propagate(system, t_section, x, ts, segments=False)
            x, t_section = head.x, ts
        else:
            x, t_section = probe.x, probe.t
    return x, t_section


def _shoot(system, t_section, x, tol, max_iter):
    """Newton on the period map from x at t_section: (x, residual, iterations, status, Jacobian): status 0
    converged, 1 not within max_iter, 2 a singular Newton matrix. The reference; the compiled backend runs the
    same loop, and the orbit's summary and checks, in two calls (:func:`benchfit.simulate.fast_steady.solve`)."""
    iterations, residual, status, J = 0, math.inf, 1, None
    damping_steps = 0
    step = np.zeros(4)
    x_prev = x
    while iterations < max_iter:
        run = backend.propagate(system, t_section, x, t_section + system.prm.period, jacobian=True, segments=False)
        r = run.x - x
        new_res = float(np.max(np.abs(r))) / max(1.0, float(np.max(np.abs(x))))
        if new_res > residual and damping_steps < 8 and iterations > 0:
            # the full Newton step increased the residual: go back half-way
            step = 0.5 * step
            x = x_prev + step
            damping_steps += 1
            iterations += 1
            continue
        damping_steps = 0
        residual, J = new_res, run.jacobian
        if residual <= tol:
            status = 0
            break
        try:
            step = np.linalg.solve(J - np.eye(4), -r)
        except np.linalg.LinAlgError:
            status = 2
            break
        x_prev = x
        x = x + step
        iterations += 1
    return x, residual, iterations, status, J


def steady_state(eps, p, xi1, xi2, q, omega, *, x0=None, t_section=0.0, tol=1e-10,
                 max_iter=40, settle_periods=4, verify_periods=2, amplitude_guess=None, kappa_contact=None,
                 fallback=True):
    """Periodic steady state of Eq. (2) at drive q and frequency omega.

    ``x0`` and ``t_section`` seed the search (continuation from a neighbouring point);
    otherwise the stuck solution scaled to ``amplitude_guess`` (default: the analytic
    maximum response) is settled for ``settle_periods`` periods first. Where Newton does not converge,
    ``fallback`` (default) marches from its last iterate and polishes
    (:func:`benchfit.simulate.periodic.with_fallback`).
    ``kappa_contact`` (kt / k1, finite) makes the contact elastic (:mod:`benchfit.simulate.jenkins_steady`);
    None or infinity is the paper's rigid contact.
    """
    if kappa_contact is not None and math.isfinite(kappa_contact):
        return jenkins_steady.steady_state(eps, p, xi1, xi2, q, omega, kappa_contact, x0=x0, t_section=t_section,
                                           tol=tol, max_iter=max_iter, settle_periods=settle_periods,
                                           verify_periods=verify_periods, amplitude_guess=amplitude_guess,
                                           fallback=fallback)
    check_params(eps, p, xi1, xi2)
    check_nonnegative("q", q)
    check_positive("omega", omega)
    prm = SystemParams(eps, p, xi1, xi2, q, omega)
    period = prm.period
    compiled = backend.name() == "compiled"
    if compiled:
        from benchfit.simulate import fast_steady

        arrays = fast_steady.kernel_arrays(prm)
        closed = stick_steady_state(prm, fast_steady.stuck(arrays))
    else:
        closed = stick_steady_state(prm)
    if closed is not None:
        return closed
    if amplitude_guess is None and x0 is None:  # a cold start's guess (a continued one starts from x0)
        from benchfit.model import max_response

        amplitude_guess = max_response(q, eps, p, xi1, xi2)

    def solve(x_seed, t_seed, iters=None):
        if x_seed is None:
            return _newton(prm, arrays if compiled else None, x0, t_section, tol, max_iter, settle_periods,
                           verify_periods, amplitude_guess)
        return _newton(prm, arrays if compiled else None, x_seed, t_seed, tol, iters or max(max_iter, 40),
                       settle_periods, verify_periods, None)

    if not fallback:
        return solve(None, None)
    system = []  # built only when the march needs it (Newton converges almost everywhere)

    def advance(t0, x, t1):
        if not system:
            system.append(System1D(prm))
        run = backend.propagate(system[0], t0, x, t1, segments=False)
        return run.x, run.t

    return with_fallback(solve, advance, period, tol)


def _newton(prm, arrays, x0, t_section, tol, max_iter, settle_periods, verify_periods, amplitude_guess):
    """Newton on the period map from x0 (None: a cold start), by the compiled backend when ``arrays`` (its
    kernel arrays) are given, else the reference loop: the orbit and its checks, as a SteadyState."""
    q, omega, period = prm.q, prm.omega, prm.period
    compiled = arrays is not None
    if compiled:
        from benchfit.simulate import fast_steady

        got = fast_steady.solve(arrays, x0, t_section, tol, max_iter, settle_periods, verify_periods, amplitude_guess)
        x, t_section, residual, iterations, status, floquet = (got["x"], got["t_section"], got["residual"],
                                                               got["iterations"], got["status"], got["floquet"])
        C, peak, events, drift = got["harmonic"], got["peak"], got["n_events"], got["drift"]
        frac = got["slip_time"] / period
        regime = _regime(got["slip_time"], got["n_stick"])
        amp, phase = abs(C), math.atan2(C.imag, C.real)
    else:
        system = System1D(prm)
        x, t_section = _start(system, x0, t_section, amplitude_guess, settle_periods)
        x, residual, iterations, status, J = _shoot(system, t_section, x, tol, max_iter)
        floquet = floquet_radius(J) if J is not None else math.nan
        run = backend.propagate(system, t_section, x, t_section + period)
        amp, phase, peak, regime, frac = _summarise(prm, run.segments, t_section, period)
        events = run.n_events
        drift = math.nan
        if status == 0 and verify_periods:
            check = backend.propagate(system, run.t, run.x, run.t + verify_periods * period, segments=False)
            drift = float(np.max(np.abs(check.x - x))) / max(1.0, float(np.max(np.abs(x))))
    converged = status == 0
    message = "singular Newton matrix" if status == 2 else ""
    if not converged:
        message = message or f"Newton did not reach tol {tol:g} in {max_iter} iterations"
    elif floquet >= 1.0:
        converged = False
        message = f"orbit found is unstable (Floquet multiplier {floquet:.4f})"
    elif verify_periods and drift > 100 * tol:
        converged = False
        message = f"orbit not periodic over {verify_periods} more periods (drift {drift:.2e})"
    # report the phase relative to t = 0 (the section time is a multiple of nothing in particular)
    return SteadyState(
        q=q, omega=omega, amplitude=amp, peak=peak, phase=phase, regime=regime,
        slip_fraction=frac, events_per_period=events, converged=converged, residual=residual,
        iterations=iterations, floquet_max=floquet, message=message,
        state0=tuple(float(v) for v in x), t_section=t_section,
    )
