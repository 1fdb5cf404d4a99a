"""The elastic (Jenkins) contact: its stuck model in closed form and the exact event-driven simulator.

Ground truths: the rigid simulator as kappa_contact -> infinity, the 2-DOF linear frequency response
while the slider holds, the energy balance of every periodic orbit, finite differences for the
Jacobian, and a dense frequency scan for the peak finder.
"""

import math

import numpy as np
import pytest

from benchfit.model import elastic
from benchfit.simulate import frequency_sweep, peak_over_frequency, steady_state
from benchfit.simulate.jenkins import ElasticSystem
from benchfit.simulate.jenkins_steady import energy_per_cycle
from benchfit.simulate.pieces import SystemParams

SHAPE = (0.073, 0.34, 0.0013, 0.006)


def test_stuck_common_mode_tends_to_the_rigid_one_and_p_inverts_it():
    eps, p = SHAPE[:2]
    rigid = math.sqrt((1 + p) / (1 + eps))
    assert elastic.stuck_common_mode(eps, p, 3.0) < rigid
    assert elastic.stuck_common_mode(eps, p, 1e9) == pytest.approx(rigid, rel=1e-8)
    for kappa in (2.0, 3.0, 10.0):
        w = elastic.stuck_common_mode(eps, p, kappa)
        assert elastic.p_for_common_mode(w, eps, kappa) == pytest.approx(p, rel=1e-12)


def test_elastic_slip_onset_tends_to_eq5():
    from benchfit import model

    t = model.thresholds(*SHAPE)
    onset = elastic.slip_onset(*SHAPE, 1e8)
    assert onset["q1"] == pytest.approx(t["q1"], rel=1e-5)
    assert onset["a1"] == pytest.approx(t["A1"], rel=1e-5)
    # a compliant contact reaches mu N later, at a larger stuck amplitude
    assert elastic.slip_onset(*SHAPE, 3.0)["a1"] > 1.05 * t["A1"]


@pytest.mark.parametrize("q, omega", [(0.1, 1.12), (1.0, 1.05)])
def test_stiff_contact_recovers_the_rigid_steady_state(q, omega):
    rigid = steady_state(*SHAPE, q, omega)
    errors = []
    for kappa in (1e3, 1e5, 1e7):
        el = steady_state(*SHAPE, q, omega, kappa_contact=kappa, x0=rigid.state0, t_section=rigid.t_section)
        assert el.converged, el.message
        errors.append(abs(el.amplitude / rigid.amplitude - 1))
    assert errors[0] > errors[1] > errors[2]
    assert errors[2] < 1e-6


def test_stuck_orbit_propagated_equals_the_two_dof_frequency_response():
    q, omega, kappa = 0.005, 1.10, 3.0
    prm = SystemParams(*SHAPE, q, omega)
    res = steady_state(*SHAPE, q, omega, kappa_contact=kappa)
    assert res.regime == "stick" and "closed form" in res.message
    run = ElasticSystem(prm, kappa).propagate(0.0, res.state0, prm.period, summary=True)
    assert run.slip_time == 0.0
    assert np.max(np.abs(run.w - np.array(res.state0))) < 1e-12
    U = complex(elastic.stuck_amplitudes(q, omega, *SHAPE, kappa)[0])
    assert 2 * run.harmonic / prm.period == pytest.approx(U, rel=1e-10)


def test_partial_slip_orbit_balances_energy_and_its_jacobian_matches_finite_differences():
    q, kappa = 0.3, 3.0
    pk = peak_over_frequency(*SHAPE, q, kappa_contact=kappa)
    res = steady_state(*SHAPE, q, pk.omega, kappa_contact=kappa)
    assert res.converged and res.regime == "partial slip"
    drive, losses = energy_per_cycle(*SHAPE, q, pk.omega, kappa, res.state0, res.t_section)
    assert losses == pytest.approx(drive, rel=1e-6)
    prm = SystemParams(*SHAPE, q, pk.omega)
    system = ElasticSystem(prm, kappa)
    w0 = np.array(res.state0)
    # a point off the orbit (inside the limit) so that every column of the Jacobian matters
    w0[4] += 0.1 / kappa
    J = system.propagate(res.t_section, w0, res.t_section + prm.period, jacobian=True).jacobian
    h = 1e-7
    for j in range(5):
        d = np.zeros(5)
        d[j] = h
        fd = (system.propagate(res.t_section, w0 + d, res.t_section + prm.period).w
              - system.propagate(res.t_section, w0 - d, res.t_section + prm.period).w) / (2 * h)
        assert np.max(np.abs(fd - J[:, j])) < 1e-5 * max(1.0, np.max(np.abs(J)))


@pytest.mark.parametrize("q", [0.1, 1.0])
def test_peak_finder_finds_the_dense_scans_maximum(q):
    kappa = 3.0
    pk = peak_over_frequency(*SHAPE, q, kappa_contact=kappa)
    assert pk.converged and "elastic" in pk.friction_law
    oms = np.linspace(pk.omega - 0.06, pk.omega + 0.06, 241)
    amps = np.array([r.amplitude if r.converged else np.nan
                     for r in frequency_sweep(*SHAPE, q, oms, direction="up", kappa_contact=kappa)])
    assert pk.amplitude >= np.nanmax(amps) * (1 - 1e-4)
    assert pk.amplitude <= np.nanmax(amps) * (1 + 1e-3)  # not invented: a scan point lies within the step


def test_compliant_contact_ramps_faster_in_partial_slip():
    """The paper's bench observation (Sec. IV): past the slip onset the amplitude rises faster than the
    rigid model's."""
    qs = (0.1, 0.5)
    rigid = [peak_over_frequency(*SHAPE, q).amplitude for q in qs]
    soft = [peak_over_frequency(*SHAPE, q, kappa_contact=3.0).amplitude for q in qs]
    assert soft[1] / soft[0] > rigid[1] / rigid[0] + 0.02


def _circular_power_balance(c, q, omega, kappa):
    """Drive power against viscous and slider losses of a co-rotating orbit (per unit time)."""
    eps, p, xi1, xi2 = SHAPE
    c2 = 2 * xi2 * math.sqrt(eps * p)
    drive = q * omega * abs((1j * c.a).real)
    viscous = 2 * xi1 * omega**2 * abs(c.a) ** 2 + c2 * omega**2 * abs(c.b) ** 2
    slider = 0.0
    if c.regime == "full slip":
        w = c.a - c.b
        z = w - c.friction / kappa  # f = kappa (w - z)
        slider = omega * abs(z)  # |f| = 1 times the slider's speed
    return drive, viscous + slider


@pytest.mark.parametrize("q, omega", [(0.02, 1.11), (0.6, 1.05), (1.5, 1.0)])
def test_circular_orbit_with_an_elastic_contact_balances_power_and_tends_to_the_rigid_one(q, omega):
    from benchfit.simulate import circular_steady_state

    kappa = 3.0
    c = circular_steady_state(*SHAPE, q, omega, kappa_contact=kappa)
    assert c is not None and "elastic" in c.friction_law
    if c.regime == "full slip":
        assert abs(c.friction) == pytest.approx(1.0, rel=1e-12)
    drive, losses = _circular_power_balance(c, q, omega, kappa)
    assert losses == pytest.approx(drive, rel=1e-9)
    rigid = circular_steady_state(*SHAPE, q, omega)
    stiff = circular_steady_state(*SHAPE, q, omega, kappa_contact=1e8)
    assert stiff.regime == rigid.regime and stiff.amplitude == pytest.approx(rigid.amplitude, rel=1e-6)


# --- the elastic contact in two dimensions under a sampled force (simulate/jenkins2d.py) ---


@pytest.mark.parametrize(("q", "omega", "regime"), [(0.05, 1.0, "stick"), (1.2, 1.0, "partial slip")])
def test_2d_elastic_contact_along_one_line_gives_the_1d_steady_state(q, omega, regime):
    """q cos(Omega t) along u, sampled 400 times a period, from the 1D Jenkins orbit's section: the motion stays on
    the line, its first harmonic over the fourth period is the shooting solution's within 1e-4 (the hold's error
    ~2e-5), the time slipping its slip fraction, and the slider dissipates what the 1D orbit's slider does."""
    from benchfit.simulate.jenkins2d import simulate_elastic_2d
    from benchfit.simulate.jenkins_steady import steady_state as elastic_steady_state

    kappa = 3.0
    ss = elastic_steady_state(*SHAPE, q, omega, kappa)
    assert ss.converged and ss.regime == regime
    n = 400
    dt = 2 * math.pi / omega / n
    t = ss.t_section + dt * np.arange(4 * n + 1)
    u, du, y, dy, zs = ss.state0
    x0 = np.array([u, 0, y, 0, du, 0, dy, 0, kappa * (u - y - zs), 0])
    r = simulate_elastic_2d(*SHAPE, kappa, np.c_[q * np.cos(omega * t), np.zeros_like(t)], dt, x0=x0)
    c = 2 * np.sum(r.u[-n - 1:-1] * np.exp(-1j * omega * t[-n - 1:-1])) / n
    assert abs(c) == pytest.approx(ss.amplitude, rel=1e-4)
    assert np.max(np.abs(r.v)) == 0.0
    assert r.slip_fraction == pytest.approx(ss.slip_fraction, abs=1e-3)
    period = ElasticSystem(SystemParams(*SHAPE, q, omega), kappa).propagate(ss.t_section, np.array(ss.state0),
                                                                            ss.t_section + 2 * math.pi / omega,
                                                                            summary=True)
    assert r.slider_work / 4 == pytest.approx(period.dissipated, rel=1e-4, abs=1e-9)


@pytest.mark.parametrize("q", [0.02, 1.5])
def test_2d_elastic_circular_drive_keeps_the_closed_form_circle(q):
    """Equal drives in quadrature from the closed-form elastic circle (twod.circular_steady_state with kappa): the
    radius stays within 1e-4 over four periods; in full slip the slider circles at radius |Z| and dissipates
    2 pi |Z| per period (w = f (1/kappa - i|Z|))."""
    from benchfit.simulate.jenkins2d import simulate_elastic_2d
    from benchfit.simulate.twod import circular_initial_state, circular_steady_state

    kappa, omega, n = 3.0, 1.0, 400
    circ = circular_steady_state(*SHAPE, q, omega, kappa_contact=kappa)
    dt = 2 * math.pi / omega / n
    t = dt * np.arange(4 * n + 1)
    z = circular_initial_state(circ)[[1, 0, 3, 2, 5, 4, 7, 6]]
    x0 = np.r_[z, circ.friction.real, circ.friction.imag]
    r = simulate_elastic_2d(*SHAPE, kappa, np.c_[q * np.cos(omega * t), q * np.sin(omega * t)], dt, x0=x0)
    np.testing.assert_allclose(np.hypot(r.u, r.v), circ.amplitude, rtol=1e-4)
    if circ.regime == "stick":
        assert r.slip_fraction == 0 and r.slider_work == 0
    else:
        radius = -((circ.a - circ.b) / circ.friction - 1 / kappa).imag
        assert r.slip_fraction == pytest.approx(1.0, abs=1e-9)
        assert r.slider_work == pytest.approx(4 * 2 * math.pi * radius, rel=1e-4)


def test_2d_elastic_contact_tends_to_the_rigid_one():
    """A random force in both directions: the stiffer the contact, the closer the motion to the rigid 2D solver's
    (the difference falls like 1/kappa: measured 3.4e-2, 4.4e-3 at kappa 100, 1000)."""
    from benchfit.simulate.forced2d import simulate_forced_2d
    from benchfit.simulate.jenkins2d import simulate_elastic_2d

    rng = np.random.default_rng(1)
    F = 0.6 * rng.standard_normal((4000, 2))
    dt = 2 * math.pi * 82 / 2000
    rigid = simulate_forced_2d(*SHAPE, F, dt)
    scale = np.max(np.abs(rigid.u))
    diffs = [np.max(np.abs(simulate_elastic_2d(*SHAPE, k, F, dt).u - rigid.u)) / scale for k in (100.0, 1000.0)]
    assert diffs[1] < 0.2 * diffs[0] and diffs[1] < 0.01


@pytest.mark.parametrize(("kw", "words"), [({"kappa_contact": 0.0}, "kappa_contact"),
                                           ({"force": np.zeros(3)}, r"\(n, 2\)"),
                                           ({"x0": np.r_[np.zeros(8), 2.0, 0.0]}, "within 1")])
def test_2d_elastic_bad_input(kw, words):
    from benchfit.errors import InputError
    from benchfit.simulate.jenkins2d import simulate_elastic_2d

    args = {"kappa_contact": 3.0, "force": np.zeros((5, 2)), "dt": 0.1}
    args.update(kw)
    with pytest.raises(InputError, match=words):
        simulate_elastic_2d(*SHAPE, **args)
