"""Verification of the exact stick-slip simulator (issue: simulator verification list)."""

import math

import numpy as np
import pytest

from benchfit import model
from benchfit.simulate import (
    System2D,
    circular_initial_state,
    circular_peak,
    circular_steady_state,
    master_curve,
    peak_over_frequency,
    simulate_tanh,
    steady_state,
    transient,
)
from benchfit.simulate.energy import cycle_energy
from benchfit.simulate.oned import System1D, first_harmonic
from benchfit.simulate.pieces import SystemParams
from tests.conftest import PAPER

OM1 = model.stuck_resonance(PAPER["eps"], PAPER["p"])
A1 = model.slip_onset_amplitude(**PAPER)


def test_stick_regime_matches_eq4_from_rest():
    # integrate from rest with the event-driven solver (no closed form involved) until settled
    q = 0.01
    prm = SystemParams(**PAPER, q=q, omega=OM1)
    system = System1D(prm)
    run = system.propagate(0.0, np.zeros(4), 3000 * prm.period)
    assert run.n_events == 0  # it never slips
    last = system.propagate(run.t, run.x, run.t + prm.period, mode=run.mode)
    amp = abs(first_harmonic(last.segments, OM1, run.t, prm.period))
    assert amp == pytest.approx(model.stick_resonant_response(q, **PAPER), rel=1e-6)
    closed = steady_state(**PAPER, q=q, omega=OM1)
    assert closed.regime == "stick" and closed.amplitude == pytest.approx(amp, rel=1e-6)


@pytest.mark.parametrize("q", [1.5, 2.0, 3.0])
def test_large_motion_matches_eq9(q):
    r = steady_state(**PAPER, q=q, omega=1.0)
    assert r.converged, r.message
    assert r.regime == "full slip"
    assert r.amplitude == pytest.approx(model.large_motion_response(q, PAPER["xi1"]), rel=1e-3)


@pytest.mark.parametrize("q", [0.05, 0.1, 0.15, 0.3, 0.45, 0.6])
def test_partial_slip_ramps_a_few_percent_above_a1(q):
    r = steady_state(**PAPER, q=q, omega=OM1)
    assert r.converged, r.message
    assert r.regime == "partial slip"
    assert 1.01 * A1 < r.amplitude < 1.15 * A1
    assert r.floquet_max < 1.0


def test_partial_slip_ramp_is_monotone_in_drive():
    amps = [steady_state(**PAPER, q=q, omega=OM1).amplitude for q in (0.05, 0.15, 0.3, 0.6)]
    assert np.all(np.diff(amps) > 0)


@pytest.mark.parametrize(
    ("q", "omega", "regime"),
    [(0.15, OM1, "partial slip"), (0.6, OM1, "partial slip"), (1.5, 1.0, "full slip"),
     (0.03, 1.118, "partial slip"), (0.04, 1.13, "stick")],
)
def test_energy_balance_over_a_steady_cycle(q, omega, regime):
    r = steady_state(**PAPER, q=q, omega=omega)
    assert r.converged, r.message
    assert r.regime == regime
    e = cycle_energy(**PAPER, q=q, omega=omega, state0=r.state0, t_section=r.t_section)
    assert (e.friction > 0) if regime != "stick" else (e.friction == 0)
    assert e.imbalance < 1e-6


def test_flat_topped_transient_at_q_015():
    tr = transient(**PAPER, q=0.15, omega=OM1, n_periods=300)
    env = tr.envelope
    assert env[0] < 0.5 * A1  # starts from rest
    flat = env[100:]
    assert flat.max() - flat.min() < 1e-3 * flat.mean()  # the flat top
    assert 1.01 * A1 < flat.mean() < 1.15 * A1
    assert tr.slipping.any() and not tr.slipping.all()
    assert tr.friction_law.startswith("exact Coulomb")


def test_tanh_baseline_agrees_with_exact_solver():
    exact = steady_state(**PAPER, q=0.15, omega=OM1)
    reg = simulate_tanh(**PAPER, q=0.15, omega=OM1, n_periods=300)
    assert reg.friction_law.startswith("tanh")
    assert reg.amplitude == pytest.approx(exact.amplitude, rel=2e-3)


def test_non_convergence_is_reported_not_hidden(monkeypatch):
    from benchfit.simulate import periodic

    r = steady_state(**PAPER, q=0.15, omega=OM1, max_iter=1, tol=1e-14, settle_periods=0, fallback=False)
    assert not r.converged
    assert "did not reach" in r.message
    # with the fallback the march ends on the orbit (tests/test_steady_fallback.py); when its budget is too
    # short to settle, the point is still reported unconverged, with both reasons
    monkeypatch.setattr(periodic, "MARCH_MAX_PERIODS", 5)
    r = steady_state(**PAPER, q=0.15, omega=OM1, max_iter=1, tol=1e-14, settle_periods=0)
    assert not r.converged
    assert "did not reach" in r.message and "time march" in r.message and "did not settle" in r.message


def test_2d_circular_drive_full_slip_with_unit_friction():
    q = 0.3
    sol = circular_steady_state(**PAPER, q=q, omega=OM1)
    assert sol.regime == "full slip"
    system = System2D(**PAPER, q=q, omega=OM1)
    period = 2 * math.pi / OM1
    z0 = circular_initial_state(sol)
    tr, z_end = system.simulate(5 * period, z0=z0)
    assert tr.slipping.all()
    f = np.hypot(tr.fx, tr.fy)
    np.testing.assert_allclose(f, 1.0, atol=1e-9)  # Eq. (14): |f_N| = 1 over the whole cycle
    np.testing.assert_allclose(z_end, z0, atol=1e-6 * np.abs(z0).max())  # periodic
    np.testing.assert_allclose(np.hypot(tr.u, tr.v), sol.amplitude, rtol=1e-7)


def test_2d_from_rest_reaches_the_closed_form_circle():
    """Equal drives in quadrature from rest: the damper starts stuck, breaks loose, and after 600 periods the path is
    the closed-form circle. Run with the vector-Coulomb solver of simulate/forced2d.py (the drive sampled 200 times a
    period); simulate/twod.py's DOP853 reference, the same from the circle, is tested by the elliptical path."""
    from benchfit.simulate.forced2d import simulate_forced_2d

    q = 0.1
    period = 2 * math.pi / OM1
    n = 200
    t = period / n * np.arange(600 * n + 1)
    r = simulate_forced_2d(PAPER["eps"], PAPER["p"], PAPER["xi1"], PAPER["xi2"],
                           np.c_[q * np.cos(OM1 * t), q * np.sin(OM1 * t)], period / n)
    sol = circular_steady_state(**PAPER, q=q, omega=OM1)
    late = np.hypot(r.u, r.v)[t > 550 * period]
    assert late.mean() == pytest.approx(sol.amplitude, rel=2e-3)
    assert r.n_events >= 1  # it started stuck and broke loose


def test_2d_lower_boundary_offset_against_1d():
    # the large-motion branches are offset by 4/pi - 1 in drive (Eqs. 9 and 20)
    offset = 4 / math.pi - 1
    for q in (1.5, 2.0):
        a1d = peak_over_frequency(**PAPER, q=q).amplitude
        a2d = circular_peak(**PAPER, q=q - offset).amplitude
        assert a2d == pytest.approx(a1d, rel=1e-2)


def test_peak_moves_above_omega1_with_drive():
    lo = peak_over_frequency(**PAPER, q=0.05)
    hi = peak_over_frequency(**PAPER, q=0.6)
    assert lo.converged and hi.converged
    assert OM1 - 1e-3 < lo.omega < hi.omega
    assert lo.amplitude == pytest.approx(steady_state(**PAPER, q=0.05, omega=lo.omega).amplitude, rel=1e-6)
    # the peak over frequency is at least the response at Omega1
    assert hi.amplitude >= steady_state(**PAPER, q=0.6, omega=OM1).amplitude


def test_master_curve_parallel_equals_serial():
    qs = [0.005, 0.15]
    serial = master_curve(**PAPER, qs=qs, workers=1)
    parallel = master_curve(**PAPER, qs=qs, workers=2)
    for a, b in zip(serial, parallel, strict=True):
        assert a.amplitude == pytest.approx(b.amplitude, rel=1e-12)
    assert serial[0].regime == "stick"
    assert serial[0].amplitude == pytest.approx(
        model.stick_response(0.005, serial[0].omega, **PAPER), rel=1e-9)


@pytest.mark.parametrize(("q", "omega"), [(0.15, OM1), (1.5, 1.0), (0.03, 1.118), (0.6, 1.17)])
def test_compiled_kernel_follows_the_reference_loop(q, omega):
    from benchfit.simulate import fast

    if not fast.available():
        pytest.skip("numba not installed")
    prm = SystemParams(**PAPER, q=q, omega=omega)
    system = System1D(prm)
    ref = system.propagate(0.0, np.zeros(4), 60 * prm.period, jacobian=True)
    got = fast.propagate_fast(system, 0.0, np.zeros(4), 60 * prm.period, jacobian=True)
    assert got.n_events == ref.n_events
    assert [s.mode for s in got.segments] == [s.mode for s in ref.segments]
    np.testing.assert_allclose(got.x, ref.x, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(got.jacobian, ref.jacobian, rtol=1e-8, atol=1e-9)


@pytest.mark.parametrize(("q", "omega"), [(0.3, OM1), (1.5, 1.0), (0.6, 1.17)])
def test_steady_state_same_with_pure_python(monkeypatch, q, omega):
    """The compiled steady state (fast.steady: Newton, Floquet check, the orbit's summary from the kernel's
    segment log, the periodicity check) takes the reference's steps and reads the orbit as the reference does."""
    fast_result = steady_state(**PAPER, q=q, omega=omega)
    monkeypatch.setenv("BENCHFIT_PURE_PYTHON", "1")
    pure = steady_state(**PAPER, q=q, omega=omega)
    assert (pure.converged, pure.regime, pure.iterations, pure.events_per_period) == \
        (fast_result.converged, fast_result.regime, fast_result.iterations, fast_result.events_per_period)
    for name in ("amplitude", "phase", "slip_fraction", "floquet_max"):
        assert getattr(pure, name) == pytest.approx(getattr(fast_result, name), rel=1e-9), name
    # the peak is read on ~256 samples a period: where a segment spans a whole number of sample steps (full slip,
    # two halves of a period) rounding can add a sample, within the sampling error (pi / 256)^2 / 2 ~ 8e-5
    assert pure.peak == pytest.approx(fast_result.peak, rel=1e-4)


def test_invalid_parameters_rejected_by_the_simulator():
    from benchfit.errors import ParameterError

    with pytest.raises(ParameterError, match="p must exceed eps"):
        steady_state(eps=0.5, p=0.34, xi1=0.0013, xi2=0.006, q=0.1, omega=1.1)
    with pytest.raises(ParameterError, match="omega must be > 0"):
        transient(**PAPER, q=0.1, omega=-1.0, n_periods=3)


def test_elliptical_drive_path_against_eqs_16_22_23():
    from benchfit.simulate.twod import elliptical_path

    q, dq = 0.3, 0.03
    path = elliptical_path(**PAPER, q=q, dq=dq, periods=60)
    circ = circular_steady_state(**PAPER, q=q, omega=OM1)
    assert path.v_extent == pytest.approx(circ.amplitude, rel=2e-3)  # the fully driven direction keeps the circle
    assert path.da == pytest.approx(model.ellipse_amplitude(dq, **PAPER))
    assert path.da < 0.1 * circ.amplitude  # "typically far smaller than A1"
    # the path stays close to a circle (Fig. 8); the analytic linear part misses the u extent by less than dA
    assert abs(path.u_extent - path.u_extent_analytic) < path.da
    assert path.u_extent < path.v_extent  # the weaker drive gives the shorter axis
    # the fast sampled solver (the default) against the DOP853 reference on the continuous drive
    ref = elliptical_path(**PAPER, q=q, dq=dq, periods=60, method="dop853")
    assert path.u_extent == pytest.approx(ref.u_extent, rel=1e-4)
    assert path.v_extent == pytest.approx(ref.v_extent, rel=1e-4)


@pytest.mark.parametrize("level", [24, 34])
def test_peak_search_does_not_miss_a_maximum_a_coarse_step_straddled(level):
    """Two levels of the paper's master curve where the peak search once returned a local value 0.3 % low:
    a narrow peak whose top did not converge on the coarse grid (q = 0.107), and a nearly flat branch that
    peaks just before its fold (q = 0.755). The search must reach the maximum a dense sweep finds."""
    from benchfit.simulate import frequency_sweep, peak_over_frequency

    shape = (0.073, 0.34, 0.0013, 0.006)
    q = float(np.geomspace(1e-3, 2.0, 40)[level])
    dense = frequency_sweep(*shape, q, np.linspace(1.10, 1.20, 201), direction="up")
    best = max(r.amplitude for r in dense if r.converged)
    assert peak_over_frequency(*shape, q).amplitude >= best * (1 - 1e-5)


def test_peak_search_follows_a_maximum_below_the_start_of_its_scan():
    """A stiff tube (p = 0.75) at 0.6 of 4/pi: the peak has moved from the stuck resonance (1.276) down to
    1.203, below where the partial-slip scan starts (0.99 Omega1). The search walks down from its first point
    while the branch rises and reaches the dense sweep's maximum (it stopped a step below the start, 0.6 %
    low, before)."""
    from benchfit.simulate import frequency_sweep, peak_over_frequency

    shape, q = (0.074, 0.7474, 3.0e-4, 0.0163), 0.76
    pk = peak_over_frequency(*shape, q)
    dense = frequency_sweep(*shape, q, np.linspace(1.15, 1.30, 151), direction="up")
    best = max(r.amplitude for r in dense if r.converged)
    assert pk.converged and pk.message == "maximum below the start of the scan"
    assert best * (1 - 1e-5) <= pk.amplitude <= best * (1 + 1e-4)


def test_peak_search_reaches_a_sharp_top_its_refinement_jumped_past():
    """A light tube (p = 0.18) at 0.12 of 4/pi: the branch rises 24 % in 0.004 and folds 0.004 past its top.
    Continued from 0.01 away, Newton does not converge near the top, so the refinement reaches its points in
    steps: the search finds the up-sweep's maximum (it was 1.6 % low)."""
    from benchfit.simulate import frequency_sweep, peak_over_frequency

    shape = (0.03923322932427319, 0.1811152245951173, 0.0009694047885928019, 0.0046778470214466055)
    q = 0.14862154988466364
    pk = peak_over_frequency(*shape, q)
    up = frequency_sweep(*shape, q, np.linspace(1.0554, 1.0779, 91), direction="up")
    best = max(r.amplitude for r in up if r.converged)
    assert pk.converged and best * (1 - 1e-5) <= pk.amplitude <= best * (1 + 1e-4), (pk.amplitude, best)


@pytest.mark.parametrize("shape, q, band, message", [
    # the scan's first point once did not converge (Newton; the time march finds it now) and the branch rises below
    # it: the maximum sits near the scan's start
    ((0.025953443727937165, 0.15877018621926703, 0.0007935473797210698, 0.0049275860232119925), 0.6144733924577547,
     (1.04, 1.10), "maximum near the start of the scan"),
    # two humps 0.016 apart, the lower-frequency one sampled 0.05 % lower and 0.3 % higher refined
    ((0.09345772425007719, 0.16572572763584992, 0.0027926129759959168, 0.009491051718558142), 0.8068918098975071,
     (1.02, 1.06), "the higher of two humps"),
    # just past the slip onset of a light tube: a peak 0.003 wide between the scan's first two points (both at half
    # its height), where steady states converge only from within about 1e-3 (reached in shorter steps)
    ((0.02309838686976028, 0.20453170038320256, 0.00048584932979558174, 0.003211636654381136), 0.06498355234683723,
     (1.0742, 1.0945), "interior maximum below a drop of the branch"),
])
def test_peak_search_refines_what_its_scan_sampled_poorly(shape, q, band, message):
    """Light tubes where the search once stopped below a dense up-sweep's maximum (0.6 %, 0.3 % and 0.7 %): a scan
    whose first point did not converge (it had no left neighbour to bracket with), a second hump sampled just
    below the highest point, and a narrow peak the scan stepped over. The search now reaches the dense maximum."""
    from benchfit.simulate import frequency_sweep, peak_over_frequency

    pk = peak_over_frequency(*shape, q)
    up = frequency_sweep(*shape, q, np.linspace(*band, 201), direction="up")
    best = max(r.amplitude for r in up if r.converged)
    assert pk.converged and pk.message == message
    assert best * (1 - 1e-5) <= pk.amplitude <= best * (1 + 1e-4), (pk.amplitude, best)


def test_peak_tracking_matches_the_search_with_fewer_solves():
    """Tracking the peaks from level to level (method='track') on the paper's 40-level curve: within 1e-5 of the
    search on every level (-4.7e-6 .. +5e-8 when written), every level past the slip onset tracked (the folds
    near 0.5 * 4/pi and the jump to the large-motion peak too), in at most 5 steady states a level on average
    (issue 13; 197 when written)."""
    from benchfit.simulate import master_curve

    qs = np.geomspace(1e-3, 2.0, 40)
    search = master_curve(**PAPER, qs=qs, workers=1)
    tracked = master_curve(**PAPER, qs=qs, method="track")
    rel = np.array([t.amplitude / s.amplitude - 1 for t, s in zip(tracked, search, strict=True)])
    assert np.abs(rel).max() < 1e-5, rel
    assert sum(r.n_points for r in tracked) <= 5 * len(qs)
    assert all(r.message.startswith("tracked") for r in tracked if r.regime != "stick")


def test_peak_tracking_matches_the_search_on_other_shapes():
    """Shapes drawn across the range benchfit meets (eps 0.02-0.2, p 0.1-1, xi1 3e-4 to 5e-3, xi2 1e-3 to 3e-2),
    on curves from half the slip onset to 2.5 times the stability boundary: the tracked peaks within 1e-4 of the
    search's on every level (the tracker handles each shape's folds, second hump and large-motion peak; within
    -6.8e-6 .. +4e-8 when written)."""
    from benchfit.model import instability_drive, slip_onset_drive
    from benchfit.simulate import master_curve

    rng = np.random.default_rng(7)
    for _ in range(4):
        shape = (rng.uniform(0.02, 0.2), np.exp(rng.uniform(np.log(0.1), 0.0)),
                 np.exp(rng.uniform(np.log(3e-4), np.log(5e-3))), np.exp(rng.uniform(np.log(1e-3), np.log(3e-2))))
        qs = np.geomspace(0.5 * slip_onset_drive(*shape), 2.5 * instability_drive(*shape), 30)
        search = master_curve(*shape, qs, workers=1)
        tracked = master_curve(*shape, qs, method="track")
        rel = np.array([t.amplitude / s.amplitude - 1 for t, s in zip(tracked, search, strict=True)])
        assert np.abs(rel).max() < 1e-4, (shape, rel)


def test_peak_tracking_finds_a_second_hump_on_a_flat_branch_early():
    """A stiff light tube (eps 0.024, p 0.88): at 0.133 of 4/pi its branch is flat to 0.2 % over 0.06 in Omega,
    with a second hump 0.16 % higher 0.04 below the tracked one. The tracker walks for it (from 0.13 * 4/pi) and
    agrees with the search there."""
    from benchfit.model import instability_drive, slip_onset_drive
    from benchfit.simulate import master_curve, peak_over_frequency

    shape = (0.02364117026781558, 0.8822683122732942, 0.00043871066342264677, 0.007699023724935389)
    qs = np.geomspace(0.5 * slip_onset_drive(*shape), 2.5 * instability_drive(*shape), 40)[:24]
    tracked = master_curve(*shape, qs, method="track")[-1]
    search = peak_over_frequency(*shape, qs[-1])
    assert tracked.amplitude == pytest.approx(search.amplitude, rel=1e-5)


class _ToyBranch:
    """A response over frequency for the tracker's peak finder alone: ``amp(omega)``, or None where it does not
    converge; counts its calls like the tracker's solver."""

    q = 1.0

    def __init__(self, amp):
        self.amp, self.n = amp, 0

    def __call__(self, near, omega):
        from types import SimpleNamespace

        self.n += 1
        a = self.amp(omega)
        return SimpleNamespace(q=self.q, omega=omega, amplitude=a if a is not None else math.nan,
                               converged=a is not None, regime="partial slip")


def test_a_peak_at_a_fold_is_the_fold_edge():
    """An upper branch rising into its fold at Omega = 1.01, where it jumps 11 % down to the lower branch: the
    bracket is bisected to the fold and the peak is its edge, to the frequency tolerance (a parabola through
    both branches would put it below the fold)."""
    from benchfit.simulate.tracking import local_peak

    fold = 1.01
    solve = _ToyBranch(lambda om: 4.4 + 2 * (om - 1.0) if om <= fold else 3.9 - 5 * (om - fold))
    peak, why = local_peak(solve, None, 1.008, 3e-3, 2e-5)
    assert why == ""
    assert fold - 2e-5 <= peak.orbit.omega <= fold
    assert peak.orbit.amplitude == pytest.approx(4.4 + 2 * (fold - 1.0), abs=1e-4)


def test_a_sharp_peak_is_not_taken_for_a_fold_and_a_peak_where_solves_fail_is_left_to_the_search():
    """A peak whose flanks fall 40 % within the first bracket is still a smooth peak, found to AMP_RTOL in a few
    steady states; a maximum against a frequency band where steady states do not converge is not reported as a
    peak (the tracker then searches the level)."""
    from benchfit.simulate.tracking import local_peak

    sharp = _ToyBranch(lambda om: 10.0 / (1 + ((om - 1.0012) / 2e-3) ** 2))
    peak, why = local_peak(sharp, None, 1.0, 3e-3, 2e-5)
    assert why == "" and peak.orbit.amplitude == pytest.approx(10.0, rel=1e-5) and sharp.n <= 14
    gap = _ToyBranch(lambda om: 4.4 + 2 * (om - 1.0) if om <= 1.01 else None)
    peak, why = local_peak(gap, None, 1.008, 3e-3, 2e-5)
    assert peak is None and "converg" in why


@pytest.mark.parametrize("shape", [tuple(PAPER.values()), (0.073, 0.27, 0.0013, 0.006), (0.05, 0.34, 0.0013, 0.006)])
def test_peak_tracking_does_not_stay_on_the_lower_hump(shape):
    """From ~0.5-0.65 * 4/pi the response has two humps on one branch, the fold-side one the tracker follows and a
    higher one nearer Omega = 1; on levels this close (the exact fit's grids) the tracker followed the lower hump,
    0.6-29 % below the search on the paper's shape. Tracking now walks down the branch and hands such a level
    to the search: never below it by more than 1e-4 (the omega tolerance's reach on a sharp peak)."""
    from benchfit.model import FOUR_OVER_PI
    from benchfit.simulate import master_curve

    qs = FOUR_OVER_PI * np.geomspace(0.45, 0.94, 14)
    search = master_curve(*shape, qs, workers=1)
    tracked = master_curve(*shape, qs, method="track")
    rel = np.array([t.amplitude / s.amplitude - 1 for t, s in zip(tracked, search, strict=True)])
    assert rel.min() > -1e-4, rel
    assert any(r.message.startswith("tracked") for r in tracked)


@pytest.mark.parametrize("kappa", [None, 3.0])
def test_the_search_stops_where_no_response_can_reach_its_maximum_and_finds_the_same(monkeypatch, kappa):
    """Above Omega = 1 the friction (at most 1, rigid or elastic) bounds the first harmonic by
    |H(Omega)| (q + 4/pi) (sweep.response_bound): exact steady states stay under it, and the search that stops
    where the bound falls below 0.9 of its best point returns the same peak, to the bit, as the full scan, in
    fewer steady states."""
    from benchfit.simulate import frequency_sweep, peak_over_frequency, sweep

    for q in (0.05, 0.4, 1.5):
        oms = np.linspace(1.0, 1.4, 41)
        for r in frequency_sweep(**PAPER, q=q, omegas=oms, direction="up", kappa_contact=kappa):
            if r.converged:
                assert r.amplitude <= sweep.response_bound(q, r.omega, PAPER["xi1"]), (q, r.omega)
    for q in (0.05, 0.4, 1.5):
        short = peak_over_frequency(**PAPER, q=q, kappa_contact=kappa)
        with monkeypatch.context() as m:
            m.setattr(sweep, "out_of_reach", lambda *a: False)
            full = peak_over_frequency(**PAPER, q=q, kappa_contact=kappa)
        assert (short.amplitude, short.omega, short.message) == (full.amplitude, full.omega, full.message)
        assert short.converged and short.n_points < full.n_points, (q, short.n_points, full.n_points)
