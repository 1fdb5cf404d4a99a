"""Stick-slip in 2D under a sampled force (simulate/forced2d.py): vector Coulomb friction, checked against the
exact 1D solver, the closed-form circular orbit, the adaptive DOP853 reference of simulate/twod.py and the
energy balance of white-noise forcing."""

import math

import numpy as np
import pytest

from benchfit.errors import InputError
from benchfit.simulate.forced import simulate_forced
from benchfit.simulate.forced2d import simulate_forced_2d
from benchfit.simulate.twod import System2D, circular_initial_state, circular_steady_state
from tests.conftest import PAPER

SHAPE = (PAPER["eps"], PAPER["p"], PAPER["xi1"], PAPER["xi2"])
DT = 2 * math.pi * 82 / 2000  # 2 kHz sampling of the 82 Hz mode


@pytest.mark.parametrize("angle", [0.0, 0.7, 2.5])
def test_a_force_along_one_direction_gives_the_1d_motion(angle):
    """A random force along one line, strong enough to slip: the motion stays on that line and equals the
    exact 1D solver's (stick closed form in both; slip by Runge-Kutta at 1e-9 here, closed form there)."""
    rng = np.random.default_rng(1)
    f = 0.6 * rng.standard_normal(6000)
    one = simulate_forced(*SHAPE, f, DT)
    two = simulate_forced_2d(*SHAPE, np.c_[f * math.cos(angle), f * math.sin(angle)], DT)
    scale = np.max(np.abs(one.u))
    assert one.slip_fraction > 0.01
    np.testing.assert_allclose(two.u, one.u * math.cos(angle), rtol=0, atol=1e-7 * scale)
    np.testing.assert_allclose(two.v, one.u * math.sin(angle), rtol=0, atol=1e-7 * scale)
    assert two.slip_fraction == pytest.approx(one.slip_fraction, abs=1e-6)


def test_a_weak_random_force_gives_two_independent_stuck_responses():
    """Below the slip onset in both directions the damper stays stuck: each component is the linear stuck
    response, the 1D solver's on that component alone (to rounding)."""
    rng = np.random.default_rng(5)
    F = 0.003 * rng.standard_normal((6000, 2))
    two = simulate_forced_2d(*SHAPE, F, DT)
    assert two.n_events == 0 and two.slip_fraction == 0
    for col, got in ((0, two.u), (1, two.v)):
        ref = simulate_forced(*SHAPE, F[:, col], DT)
        np.testing.assert_allclose(got, ref.u, rtol=0, atol=1e-10 * np.max(np.abs(ref.u)))


@pytest.mark.parametrize(("q", "regime"), [(0.05, "stick"), (1.6, "full slip")])
def test_a_sampled_circular_drive_keeps_the_closed_form_circle(q, regime):
    """Equal drives in quadrature, sampled 400 times a period, from the closed-form circular orbit: over four
    periods the radius stays the closed form's within 1e-4 (the hold's interpolation error is ~2e-5)."""
    eps, p, xi1, xi2 = SHAPE
    omega = 1.02
    circ = circular_steady_state(eps, p, xi1, xi2, q, omega)
    assert circ.regime == regime
    n = 400
    dt = 2 * math.pi / omega / n
    t = dt * np.arange(4 * n + 1)
    # twod's drive is (q sin, q cos) on (v, u) with the state (v, u, x, y, ...): here (u, v, y, x, u', ...)
    z = circular_initial_state(circ)
    x0 = z[[1, 0, 3, 2, 5, 4, 7, 6]]
    r = simulate_forced_2d(eps, p, xi1, xi2, np.c_[q * np.cos(omega * t), q * np.sin(omega * t)], dt, x0=x0)
    radius = np.hypot(r.u, r.v)
    np.testing.assert_allclose(radius, circ.amplitude, rtol=1e-4)
    assert r.slip_fraction == pytest.approx(0.0 if regime == "stick" else 1.0, abs=1e-9)


def test_an_elliptical_drive_follows_the_adaptive_reference():
    """Unequal drives (q sin, (q - dq) cos) from the circular orbit: the path turns into an ellipse, the slip
    direction turning unevenly. The trajectory equals simulate/twod.py's DOP853 integration of the continuous
    drive within 2e-5 of the amplitude (the force here is that drive sampled 1000 times a period). (The reference
    cannot follow stops: its step collapses where the direction is stiff; the convergence test covers them.)"""
    eps, p, xi1, xi2 = SHAPE
    q, dq, omega = 1.6, 0.5, 1.0
    n, periods = 1000, 4
    dt = 2 * math.pi / omega / n
    t = dt * np.arange(periods * n + 1)
    z0 = circular_initial_state(circular_steady_state(eps, p, xi1, xi2, q, omega))
    ref, _ = System2D(eps, p, xi1, xi2, q, omega, dq=dq).simulate(t[-1], z0=z0, points_per_period=n, rtol=1e-11,
                                                                  atol=1e-13)
    r = simulate_forced_2d(eps, p, xi1, xi2, np.c_[(q - dq) * np.cos(omega * t), q * np.sin(omega * t)], dt,
                           x0=z0[[1, 0, 3, 2, 5, 4, 7, 6]])
    u_ref = np.interp(t, ref.t, ref.u)
    v_ref = np.interp(t, ref.t, ref.v)
    scale = np.max(np.hypot(u_ref, v_ref))
    radius = np.hypot(r.u, r.v)
    assert np.ptp(radius) > 0.01 * np.mean(radius)  # no longer the circle
    np.testing.assert_allclose(r.u, u_ref, rtol=0, atol=2e-5 * scale)
    np.testing.assert_allclose(r.v, v_ref, rtol=0, atol=2e-5 * scale)


def test_random_2d_slip_converges_to_the_tight_solution():
    """A random force in both directions, slipping with hundreds of stops and starts: the defaults (rtol 1e-9, the
    slaved direction below 1e-2) equal a run at rtol 1e-12 with the exact direction down to 1e-5 of the velocity
    scale within 1e-4 of the amplitude, and the slip fraction within 3e-4 of itself (measured: 1e-4)."""
    rng = np.random.default_rng(4)
    F = 0.6 * rng.standard_normal((8000, 2))
    fast = simulate_forced_2d(*SHAPE, F, DT)
    tight = simulate_forced_2d(*SHAPE, F, DT, rtol=1e-12, slaved_below=1e-5)
    scale = np.max(np.hypot(tight.u, tight.v))
    assert fast.n_events > 200 and 0.02 < fast.slip_fraction < 0.5
    np.testing.assert_allclose(fast.u, tight.u, rtol=0, atol=1e-4 * scale)
    np.testing.assert_allclose(fast.v, tight.v, rtol=0, atol=1e-4 * scale)
    assert fast.slip_fraction == pytest.approx(tight.slip_fraction, rel=3e-4)


def test_damper_against_ground_under_2d_white_noise_balances_energy():
    """eps and p very large hold the damper still: r'' + 2 xi1 r' + r + r'/|r'| = w(t), both components of w white
    of two-sided density S0 (sample variance 2 pi S0 / dt). The power the force puts in equals what friction and
    viscosity take out, E[w.r'] = E|r'| + 2 xi1 E|r'|^2, within 1 % (the record's own balance: the energy is
    conserved by the solver); and both equal 2 pi S0 (Ito) within the Monte Carlo error (1D runs of this length
    scatter by +-6 % from seed to seed; measured here 7 % high)."""
    eps, p, xi1, xi2 = 100.0, 1e4, 1e-4, 1e-3
    dt, n, s0 = 0.05, 400_000, 2.34
    rng = np.random.default_rng(1)
    F = rng.standard_normal((n, 2)) * math.sqrt(2 * math.pi * s0 / dt)
    r = simulate_forced_2d(eps, p, xi1, xi2, F, dt)
    keep = slice(n // 10, None)
    speed = np.hypot(r.du, r.dv)[keep]
    out = np.mean(speed) + 2 * xi1 * np.mean(speed**2)
    work = np.mean(F[keep, 0] * r.du[keep] + F[keep, 1] * r.dv[keep])
    assert out == pytest.approx(work, rel=0.01)
    assert out == pytest.approx(2 * math.pi * s0, rel=0.12)


def test_compiled_and_reference_loops_agree():
    rng = np.random.default_rng(2)
    F = 0.8 * rng.standard_normal((400, 2))
    fast = simulate_forced_2d(*SHAPE, F, DT, compiled=True)
    ref = simulate_forced_2d(*SHAPE, F, DT, compiled=False)
    assert fast.n_events == ref.n_events > 5
    np.testing.assert_allclose(fast.u, ref.u, rtol=0, atol=1e-9 * np.max(np.abs(ref.u)))
    again = simulate_forced_2d(*SHAPE, F, DT)
    np.testing.assert_array_equal(again.u, fast.u)


@pytest.mark.parametrize(("force", "dt", "words"), [(np.zeros(5), 0.1, r"\(n, 2\)"),
                                                     (np.zeros((1, 2)), 0.1, "at least 2"),
                                                     (np.array([[0.0, 1.0], [np.nan, 0.0]]), 0.1, "finite"),
                                                     (np.zeros((4, 2)), -1.0, "dt must be > 0")])
def test_bad_input(force, dt, words):
    with pytest.raises(InputError, match=words):
        simulate_forced_2d(*SHAPE, force, dt)
