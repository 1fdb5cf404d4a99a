"""Periodic steady states of the 1D system with an elastic contact, by shooting on the exact period map.

The same contract as :func:`benchfit.simulate.steady.steady_state` (a :class:`SteadyState`, converged only
when the orbit is periodic to ``tol``, stable, and stays periodic over ``verify_periods`` more periods), on
the 5-state w = (u, u', y, y', z) of :mod:`benchfit.simulate.jenkins`. When the elastic stuck response needs
less than mu N over the whole cycle it is the steady state (closed form, :mod:`benchfit.model.elastic`).
"""

import math

import numpy as np

from benchfit.model import elastic as elastic_model
from benchfit.model.validation import check_nonnegative, check_params, check_positive
from benchfit.simulate.jenkins import ElasticSystem
from benchfit.simulate.periodic import SteadyState, with_fallback
from benchfit.simulate.pieces import SystemParams

FRICTION_LAW = "elastic Coulomb contact (Jenkins element, event-driven)"


def _stuck(prm: SystemParams, kappa):
    """(U, Y, F) of the elastically stuck response (:func:`benchfit.model.elastic.stuck_response`)."""
    U, Y = elastic_model.stuck_response(prm.q, prm.omega, prm.eps, prm.p, prm.xi1, prm.xi2, kappa)
    return U, Y, kappa * (U - Y)


def stuck_steady_state(prm: SystemParams, kappa, stuck=None):
    """The closed-form elastically stuck steady state, or None when its contact force would exceed mu N.
    ``stuck``: (U, Y, F) when already computed."""
    U, Y, F = stuck or _stuck(prm, kappa)
    if abs(F) > 1.0:
        return None
    w = prm.omega
    state = (U.real, (1j * w * U).real, Y.real, (1j * w * Y).real, 0.0)
    return SteadyState(q=prm.q, omega=w, amplitude=abs(U), peak=abs(U), phase=math.atan2(U.imag, U.real),
                       regime="stick", slip_fraction=0.0, events_per_period=0, converged=True, residual=0.0,
                       iterations=0, floquet_max=math.nan, friction_law=FRICTION_LAW,
                       message=f"closed form (contact force {abs(F):.4g} of mu N)", state0=state, t_section=0.0,
                       path="closed form")


def _start(prm: SystemParams, stuck, amplitude_guess):
    """The elastic stuck state at t = 0 (slider at zero), scaled down to a guessed amplitude."""
    U, Y, _ = stuck
    scale = min(1.0, amplitude_guess / abs(U)) if amplitude_guess else 1.0
    w = prm.omega
    return scale * np.array([U.real, (1j * w * U).real, Y.real, (1j * w * Y).real, 0.0])


def steady_state(eps, p, xi1, xi2, q, omega, kappa_contact, *, x0=None, t_section=0.0, tol=1e-10, max_iter=40,
                 settle_periods=4, verify_periods=2, amplitude_guess=None, fallback=True):
    """Periodic steady state with the elastic contact ``kappa_contact`` = kt / k1 at drive q and frequency
    omega; ``x0`` (5 states) and ``t_section`` seed it (continuation), else the stuck state scaled to
    ``amplitude_guess`` (default: the rigid analytic maximum response) settles ``settle_periods`` first. Where
    Newton does not converge, ``fallback`` marches from its last iterate and polishes
    (:func:`benchfit.simulate.periodic.with_fallback`)."""
    if fallback:
        check_params(eps, p, xi1, xi2)
        check_nonnegative("q", q)
        check_positive("omega", omega)
        check_positive("kappa_contact", kappa_contact)
        prm = SystemParams(eps, p, xi1, xi2, q, omega)
        system = []  # built only when the march needs it

        def solve(x_seed, t_seed, iters=None):
            if x_seed is None:
                return steady_state(eps, p, xi1, xi2, q, omega, kappa_contact, x0=x0, t_section=t_section, tol=tol,
                                    max_iter=max_iter, settle_periods=settle_periods,
                                    verify_periods=verify_periods, amplitude_guess=amplitude_guess, fallback=False)
            return steady_state(eps, p, xi1, xi2, q, omega, kappa_contact, x0=x_seed, t_section=t_seed, tol=tol,
                                max_iter=iters or max(max_iter, 40), verify_periods=verify_periods, fallback=False)

        def advance(t0, w, t1):
            if not system:
                system.append(ElasticSystem(prm, kappa_contact))
            run = system[0].propagate(t0, w, t1)
            return run.w, run.t

        return with_fallback(solve, advance, prm.period, tol)
    check_params(eps, p, xi1, xi2)
    check_nonnegative("q", q)
    check_positive("omega", omega)
    check_positive("kappa_contact", kappa_contact)
    prm = SystemParams(eps, p, xi1, xi2, q, omega)
    stuck = _stuck(prm, kappa_contact)
    closed = stuck_steady_state(prm, kappa_contact, stuck)
    if closed is not None:
        return closed
    system = ElasticSystem(prm, kappa_contact)
    period = prm.period
    if x0 is None:
        if amplitude_guess is None:
            from benchfit.model import max_response

            amplitude_guess = max_response(q, eps, p, xi1, xi2)
        w = _start(prm, stuck, amplitude_guess)
        t_section = 0.0
        if settle_periods > 0:
            run = system.propagate(0.0, w, settle_periods * period)
            w, t_section = run.w, run.t
    else:
        w = np.asarray(x0, dtype=float)
        if w.size == 4:  # a rigid orbit as the seed: the slider where the offset was
            w = np.append(w, w[0] - w[2])
    got = system.steady(t_section, w, tol, max_iter, verify_periods)
    w, residual, iterations, floquet = got["w"], got["residual"], got["iterations"], got["floquet"]
    converged, message = got["status"] == 0, ""
    if not converged:
        message = f"Newton did not reach tol {tol:g} in {max_iter} iterations"
    elif floquet >= 1.0 + 1e-9:
        converged = False
        message = f"orbit found is unstable (Floquet multiplier {floquet:.4f})"
    elif verify_periods and got["drift"] > 100 * tol:
        converged = False
        message = f"orbit not periodic over {verify_periods} more periods (drift {got['drift']:.2e})"
    C = 2.0 * got["harmonic"] / period
    frac = got["slip_time"] / period
    regime = "stick" if frac == 0.0 else ("full slip" if frac >= 1.0 - 1e-12 else "partial slip")
    return SteadyState(q=q, omega=omega, amplitude=abs(C), peak=0.5 * (got["u_max"] - got["u_min"]),
                       phase=math.atan2(C.imag, C.real), regime=regime, slip_fraction=frac,
                       events_per_period=got["n_events"], converged=converged, residual=residual,
                       iterations=iterations, floquet_max=floquet, friction_law=FRICTION_LAW, message=message,
                       state0=tuple(float(v) for v in w), t_section=t_section)


def energy_per_cycle(eps, p, xi1, xi2, q, omega, kappa_contact, state0, t_section):
    """(input, viscous + friction) work per period of a claimed orbit, from a dense sampling of it.

    The drive's work int q cos(Omega t) u' dt must equal the viscous losses int 2 xi1 u'^2 + c2 y'^2 dt plus
    the slider's int |dz| (friction 1 in units of phi_d mu N): the balance every steady state obeys."""
    prm = SystemParams(eps, p, xi1, xi2, q, omega)
    system = ElasticSystem(prm, kappa_contact)
    n = 4000
    ts = t_section + np.linspace(0.0, prm.period, n + 1)
    ws = [np.asarray(state0, dtype=float)]
    friction = 0.0
    for a, b in zip(ts[:-1], ts[1:], strict=True):
        run = system.propagate(a, ws[-1], b, summary=True)
        ws.append(run.w)
        friction += run.dissipated
    W = np.array(ws)
    from scipy.integrate import simpson

    drive = simpson(q * np.cos(omega * ts) * W[:, 1], x=ts)
    viscous = simpson(2 * xi1 * W[:, 1] ** 2 + prm.c2 * W[:, 3] ** 2, x=ts)
    return float(drive), float(viscous + friction)
