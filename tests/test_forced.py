"""Exact 1D stick-slip under a sampled force (simulate/forced.py), checked against the harmonic solver
and the linear stuck system."""

import math

import numpy as np
import pytest

from benchfit.errors import InputError
from benchfit.simulate import frequency_sweep
from benchfit.simulate.forced import simulate_forced
from tests.conftest import PAPER

SHAPE = (PAPER["eps"], PAPER["p"], PAPER["xi1"], PAPER["xi2"])


@pytest.mark.parametrize(("q", "omega", "regime"), [(0.15, 1.08, "stick"), (0.4, 1.11, "partial slip"),
                                                     (1.6, 1.03, "partial slip"), (1.6, 1.0, "full slip")])
def test_a_sampled_sinusoid_reproduces_the_periodic_steady_state(q, omega, regime):
    """q cos(Omega t) sampled 400 times a period, from the steady state's section: the first harmonic of the last
    of four periods equals the shooting solution's within 1e-4 (the hold's interpolation error is ~2e-5)."""
    [ss] = frequency_sweep(*SHAPE, q, [omega])
    assert ss.converged and ss.regime == regime
    n = 400
    dt = 2 * math.pi / omega / n
    t = ss.t_section + dt * np.arange(4 * n + 1)
    r = simulate_forced(*SHAPE, q * np.cos(omega * t), dt, x0=ss.state0 or None)
    c = 2 * np.sum(r.u[-n - 1:-1] * np.exp(-1j * omega * t[-n - 1:-1])) / n
    assert abs(c) == pytest.approx(ss.amplitude, rel=1e-4)
    assert r.slip_fraction == pytest.approx(ss.slip_fraction, abs=0.01)


def test_a_weak_random_force_gives_the_linear_stuck_response():
    """Below the slip onset the damper stays stuck and the system is the linear one of Eq. (3): the same
    piecewise-linear force through scipy's linear simulation (first-order hold) gives the same u."""
    from scipy import signal

    eps, p, xi1, xi2 = SHAPE
    m, zeta = 1 + eps, xi1 + xi2 * math.sqrt(eps * p)
    rng = np.random.default_rng(5)
    dt = 2 * math.pi * 82 / 2000
    force = 0.002 * rng.standard_normal(6000)
    r = simulate_forced(*SHAPE, force, dt)
    assert r.n_events == 0 and r.slip_fraction == 0
    sys_ = signal.lti([[0, 1], [-(1 + p) / m, -2 * zeta / m]], [[0], [1 / m]], [[1, 0]], [[0]])
    _, u, _ = signal.lsim(sys_, force, dt * np.arange(force.size), interp=True)
    np.testing.assert_allclose(r.u, u, atol=1e-9 * np.max(np.abs(u)))


def test_compiled_and_reference_loops_agree_while_slipping():
    rng = np.random.default_rng(2)
    dt = 2 * math.pi * 82 / 2000
    force = 1.0 * rng.standard_normal(3000)
    fast = simulate_forced(*SHAPE, force, dt, compiled=True)
    ref = simulate_forced(*SHAPE, force, dt, compiled=False)
    assert fast.n_events == ref.n_events > 50
    np.testing.assert_allclose(fast.u, ref.u, rtol=0, atol=1e-9 * np.max(np.abs(ref.u)))
    assert 0 < fast.slip_fraction < 1
    again = simulate_forced(*SHAPE, force, dt)
    np.testing.assert_array_equal(again.u, fast.u)  # deterministic


def test_friction_limits_the_response_of_a_strong_random_force():
    """The same force, 30 times stronger: the damper slips, and dissipates, so the rms grows less than 30 times
    (the stuck response is linear in the force); with the damper far heavier it stays stuck."""
    rng = np.random.default_rng(3)
    dt = 2 * math.pi * 82 / 2000
    force = 0.02 * rng.standard_normal(20000)
    weak = simulate_forced(*SHAPE, force, dt)
    strong = simulate_forced(*SHAPE, 30 * force, dt)
    assert weak.slip_fraction == 0 and strong.slip_fraction > 0.01
    assert np.std(strong.u) < 0.9 * 30 * np.std(weak.u)


@pytest.mark.parametrize(("force", "dt", "words"), [([1.0], 0.1, "at least 2"), ([1.0, np.nan], 0.1, "finite"),
                                                     ([0.0, 1.0], 0.0, "dt must be > 0")])
def test_bad_input(force, dt, words):
    with pytest.raises(InputError, match=words):
        simulate_forced(*SHAPE, force, dt)


def test_damper_against_ground_under_white_noise_balances_energy_and_matches_stochastic_averaging():
    """eps and p very large hold the damper still: u'' + 2 xi1 u' + u + sgn(u') = w(t), w white of two-sided
    density S0 (sample variance 2 pi S0 / dt). Energy balance: E|u'| + 2 xi1 E[u'^2] = pi S0; stochastic
    averaging of the undamped Coulomb oscillator: E[u^2] = 3 pi^4 S0^2 / 16 (f = omega = 1). Measured when
    written: 1.1 % and 2.3 % low."""
    eps, p, xi1, xi2 = 100.0, 1e4, 1e-4, 1e-3
    dt, n, s0 = 0.05, 400_000, 2.34
    rng = np.random.default_rng(1)
    r = simulate_forced(eps, p, xi1, xi2, rng.standard_normal(n) * math.sqrt(2 * math.pi * s0 / dt), dt)
    assert np.max(np.abs(r.y)) < 0.01  # the reinforcing tube does not move: friction against ground
    u, v = r.u[n // 10:], r.du[n // 10:]
    assert np.mean(np.abs(v)) + 2 * xi1 * np.mean(v**2) == pytest.approx(math.pi * s0, rel=0.03)
    assert np.mean(u**2) == pytest.approx(3 * math.pi**4 * s0**2 / 16, rel=0.06)
