"""The RF loop (benchfit.rfloop) against physics it did not make: the closed forms of projection/rf.py, the linear
loop's error transfer function, LLRFLibsPy's cavity simulation, and its own exact stepping for the fast path."""

import math

import numpy as np
import pytest
from scipy import signal

from benchfit.projection import rf
from benchfit.rfloop import cavity as cav
from benchfit.rfloop import fastpath as fp
from benchfit.rfloop import kernel, need
from benchfit.rfloop.settings import LoopSettings, RFCavity, make_loop, problems

# the example's cavity: 106 MHz, 1 MV, R/Q 472 ohm, 7 W in the walls
RFC = RFCavity(f_r_hz=106e6, v_acc_v=1e6, r_over_q_ohm=472.0, q0=1e12 / (7.0 * 472.0))
QL = 5e6


def settings(**kw):
    base = dict(amplifier_max_w=1e6, kp=100.0, ki=1e4, loop_delay_s=2e-6, loop_sample_rate_hz=1e5,
                lock_phase_deg=1.0, lock_amplitude_rel=0.01, hold_s=0.005, lorentz_hz_per_mv2=0.0,
                loaded_q_range=(1e6, 2e7), loaded_q_points=5)
    base.update(kw)
    return LoopSettings(**base)


def stuck_mode_detuning(seconds, fs, rms_hz, f_mode=95.0, zeta=0.005, seed=1):
    """A stuck damper's detuning: a linear resonator under white noise (scipy's filter, not benchfit's solver)."""
    w0 = 2 * math.pi * f_mode
    b, a, _ = signal.cont2discrete(([w0**2], [1, 2 * zeta * w0, w0**2]), 1 / fs, method="bilinear")
    x = signal.lfilter(b.ravel(), a, np.random.default_rng(seed).standard_normal(int(seconds * fs)))
    return x / np.std(x) * rms_hz


@pytest.mark.parametrize("halves", [0.0, 0.5, 2.0])
def test_steady_forward_power_equals_the_closed_form(halves):
    """A constant detuning, no noise, the amplifier unlimited: the loop's forward power is projection/rf.py's."""
    loop = make_loop(RFC, settings(), QL, 1000.0)
    f_half = RFC.f_r_hz / (2 * QL)
    det = np.full(2000, halves * f_half)
    tr = fp.exact_response(np.r_[0.0, det], loop)  # a step from on tune: the loop settles within 2 s
    p = tr.forward_power_w()[-1]
    want = rf.forward_power_w(RFC.v_acc_v, RFC.r_over_q_ohm, RFC.q0, QL, RFC.f_r_hz, halves * f_half)
    assert p == pytest.approx(want, rel=1e-3)
    assert abs(tr.out[-1, kernel.AMPLITUDE]) < 1e-6 and abs(tr.out[-1, kernel.PHASE]) < 1e-6  # on the set point


def test_saturated_field_settles_at_the_closed_form():
    """The amplifier below what the detuning needs: the field settles where the limited drive holds it."""
    halves = 0.5
    f_half = RFC.f_r_hz / (2 * QL)
    need_w = rf.forward_power_w(RFC.v_acc_v, RFC.r_over_q_ohm, RFC.q0, QL, RFC.f_r_hz, halves * f_half)
    loop = make_loop(RFC, settings(), QL, 1000.0, amplifier_max_w=0.8 * need_w)
    tr = fp.exact_response(np.r_[0.0, np.full(3000, halves * f_half)], loop)
    want = float(cav.saturated_field(loop.u_max, 2 * math.pi * halves * f_half, loop.w_half))
    assert 1.0 + tr.out[-1, kernel.AMPLITUDE] == pytest.approx(want, rel=1e-3)
    assert tr.out[-1, kernel.POWER] * loop.p1_w == pytest.approx(0.8 * need_w, rel=1e-9)
    assert tr.out[-100:, kernel.SATURATED].min() == loop.m  # every step clipped


def test_phase_error_spectrum_is_the_detuning_spectrum_through_the_error_transfer_function():
    """A stuck damper (a linear detuning), the amplifier unlimited: S_phi(f) = |H(f)|^2 S_domega(f) over the mode's
    band, with H the continuous-time closed form (delay included)."""
    fs = 10_000.0
    s = settings()
    loop = make_loop(RFC, s, QL, fs)
    det = stuck_mode_detuning(20.0, fs, rms_hz=2.0, f_mode=80.0)
    tr = fp.exact_response(det, loop)
    f, s_det = signal.welch(2 * math.pi * det, fs, nperseg=8192)
    _, s_phi = signal.welch(tr.out[:, kernel.PHASE], fs, nperseg=8192)
    band = (f > 60) & (f < 100)
    h2 = np.abs(cav.phase_transfer(f[band], loop.w_half, s.kp, s.ki, s.loop_delay_s)) ** 2
    ratio = s_phi[band] / (s_det[band] * h2)
    assert np.all(np.abs(ratio - 1) < 0.05), ratio
    # and not the open cavity's: the loop suppresses the phase error by its gain
    open_h2 = np.abs(cav.phase_transfer(f[band], loop.w_half, 0.0, 0.0, 0.0)) ** 2
    assert np.all(s_phi[band] < 0.05 * s_det[band] * open_h2)


llrflibs = pytest.importorskip("llrflibs.rf_sim")


def _peer_cavity(half_bw, detuning, drive, v0, ts, steps):
    """LLRFLibsPy's standing-wave cavity, stepped with its own sim_scav_step (forward voltage v_f: the field the
    forward wave alone holds on tune is 2 beta / (1 + beta) v_f)."""
    beta = RFC.q0 / QL - 1.0
    vf = drive * (1.0 + beta) / (2.0 * beta)
    vc = v0
    out = np.empty(steps, complex)
    for k in range(steps):
        _, vc, _, _, _ = llrflibs.sim_scav_step(half_bw, detuning, detuning, vf, 0j, vc, ts, beta=beta)
        out[k] = vc
    return out


def _open_cavity(det_rad_s, v0, fs_det, m):
    """benchfit's kernel with no feedback (K_p = K_i = 0: the drive is the feed-forward, 1)."""
    loop = make_loop(RFC, settings(kp=0.0, ki=0.0, loop_delay_s=0.0, loop_sample_rate_hz=fs_det * m), QL, fs_det)
    out = np.zeros((det_rad_s.size, kernel.N_OUT))
    state = np.array([v0, 0j])
    kernel.run_loop(det_rad_s, 0, det_rad_s.size, loop.m, loop.dt, loop.w_half, 0.0, 0.0, 0, math.inf, 0.0, state,
                    np.full(1, v0), 0, out)
    v = (1.0 + out[:, kernel.AMPLITUDE]) * np.exp(1j * out[:, kernel.PHASE])
    return v, loop


def test_drive_step_agrees_with_llrflibs():
    """The empty cavity filled by a drive step (on tune and detuned): the field within 1e-3 of LLRFLibsPy's."""
    fs_det, m = 2000.0, 500  # 1 MHz steps; the peer's Euler steps at 1 MHz are good to ~3e-5 over the fill
    for det_hz in (0.0, 7.0):
        n = 200  # 0.1 s, six cavity time constants
        v, loop = _open_cavity(np.full(n + 1, 2 * math.pi * det_hz), 0j, fs_det, m)
        peer = _peer_cavity(loop.w_half, 2 * math.pi * det_hz, 1.0, 0j, loop.dt, n * m)
        assert np.max(np.abs(v[1:n] - peer[m - 1:(n - 1) * m:m])) < 1e-3


def test_detuning_step_agrees_with_llrflibs():
    """The cavity full on tune, the detuning steps to 1.5 half-bandwidths: the field within 1e-3 of LLRFLibsPy's."""
    fs_det, m = 2000.0, 500
    n = 200
    f_half = RFC.f_r_hz / (2 * QL)
    det = np.full(n + 1, 2 * math.pi * 1.5 * f_half)
    v, loop = _open_cavity(det, 1.0 + 0j, fs_det, m)
    peer = _peer_cavity(loop.w_half, det[0], 1.0, 1.0 + 0j, loop.dt, n * m)
    assert np.max(np.abs(v[1:n] - peer[m - 1:(n - 1) * m:m])) < 1e-3
    assert abs(v[n - 1]) == pytest.approx(float(cav.saturated_field(1.0, det[0], loop.w_half)), rel=1e-3)


def _records(n, seconds=20.0, rms=3.0):
    return [stuck_mode_detuning(seconds, 1000.0, rms, seed=11 + k) for k in range(n)]


def test_fast_path_agrees_with_the_exact_loop_saturated_and_not():
    """The linear response plus exact stretches gives the exact loop's figures, with headroom and in saturation."""
    det = _records(1)[0]
    # unlimited; saturating at the peaks; often; always (below the on-tune power: the linear response must still be
    # the unlimited loop's)
    for pmax in (1e6, 170.0, 135.0, 100.0):
        loop = make_loop(RFC, settings(), QL, 1000.0, amplifier_max_w=pmax)
        ex = fp.exact_response(det, loop).summary(1.0, 0.01, 0.005)
        fa = fp.fast_response(det, loop, phase_lim_rad=math.radians(1.0))
        sf = fa.summary(1.0, 0.01, 0.005)
        assert sf["phase_error_rms_deg"] == pytest.approx(ex["phase_error_rms_deg"], rel=2e-3)
        for key in ("forward_power_mean_w", "forward_power_p999_w", "forward_power_max_w"):
            assert sf[key] == pytest.approx(ex[key], rel=1e-3), key
        assert sf["saturation_fraction"] == pytest.approx(ex["saturation_fraction"], rel=0.01, abs=1e-6)
        assert sf["amplitude_error_rms"] == pytest.approx(ex["amplitude_error_rms"], rel=0.01, abs=1e-5)
        assert sf["episodes"] == ex["episodes"]
        if 100.0 < pmax < 1e3:
            assert 0 < fa.exact_fraction < 1


def test_power_needed_is_bracketed_by_the_exact_loop():
    """The amplifier power the bisection finds holds lock over every record in the exact loop, and 2 % less
    does not."""
    s = settings()
    dets = _records(2)
    real = need.Realisations(dets, 1000.0, RFC, s)
    p, _ = need.power_needed(real, QL)
    assert p is not None

    def losses(power):
        loop = make_loop(RFC, s, QL, 1000.0, amplifier_max_w=power)
        return sum(fp.exact_response(d, loop).summary(1.0, 0.01, 0.005)["lock_losses"] for d in dets)

    assert losses(p) == 0
    assert losses(p / 1.02) > 0
    # between the on-tune power and what the detuning's peak asks of an unlimited amplifier
    assert make_loop(RFC, s, QL, 1000.0).p1_w < p < real.max_demand_w(QL)


def test_narrower_bandwidth_trades_power_on_tune_against_power_for_detuning():
    """The least power over loaded Q: a small detuning wants a narrow bandwidth (high Q_L), a large one a wide."""
    s = settings(loaded_q_range=(1e6, 2e7), loaded_q_points=5)
    small = need.best_loaded_q(need.Realisations(_records(1, 10.0, rms=0.5), 1000.0, RFC, s))
    large = need.best_loaded_q(need.Realisations(_records(1, 10.0, rms=3.0), 1000.0, RFC, s))
    assert small[0] > 1.5 * large[0]
    assert small[1] < large[1]


def test_lock_losses_per_hour_interval_is_garwoods():
    assert fp.rate_per_hour(0, 1.0) == pytest.approx((0.0, 0.0, 3.6889), abs=1e-4)
    rate, lo, hi = fp.rate_per_hour(10, 2.0)
    assert (rate, lo, hi) == pytest.approx((5.0, 4.7954 / 2, 18.3904 / 2), abs=1e-3)


def test_hold_rule_counts_an_episode_once_and_only_past_hold():
    ph = np.zeros(100)
    ph[10:15] = 0.1  # 5 ms out at 1 kHz: not longer than 5 ms
    ph[40:60] = 0.1  # 20 ms: one episode
    assert fp.lock_loss_episodes(ph, np.zeros(100), 1000.0, 0.05, 0.01, 0.005) == [(40, 60)]


@pytest.mark.parametrize(("change", "key"), [
    (dict(kp=-1.0), "kp"),
    (dict(ki=-5.0), "ki"),
    (dict(loop_delay_s=0.02), "loop_delay_s"),
    (dict(amplifier_max_w=5.0), "amplifier_max_w"),
    (dict(loaded_q_range=(1e6, 1e9)), "loaded_q_range"),
    (dict(loaded_q_range=(2e7, 1e6)), "loaded_q_range"),
    (dict(kp=5000.0, loop_sample_rate_hz=2e4), "kp"),
])
def test_physically_wrong_settings_are_named(change, key):
    found = problems(RFC, settings(**change))
    assert [k for k, _ in found] == [key]


def test_default_like_settings_have_no_problem():
    assert problems(RFC, settings()) == []


def test_lorentz_detuning_shifts_the_saturated_field_to_its_fixed_point():
    """Lorentz-force detuning, the tuner holding the set point on tune: at the set point it detunes nothing (the
    unsaturated loop holds the closed-form power); with the amplifier too weak the field sags, the cavity detunes by
    -K_L V_acc^2 (|V|^2 - 1), and the field settles where |V| = u_max / |1 - i delta_omega(|V|) / omega_half|."""
    from scipy.optimize import brentq

    k_l = 5.0  # Hz/MV^2
    f_half = RFC.f_r_hz / (2 * QL)
    det_hz = 0.5 * f_half
    s = settings(lorentz_hz_per_mv2=k_l)
    free = make_loop(RFC, s, QL, 1000.0)
    tr = fp.exact_response(np.r_[0.0, np.full(2000, det_hz)], free)
    want = rf.forward_power_w(RFC.v_acc_v, RFC.r_over_q_ohm, RFC.q0, QL, RFC.f_r_hz, det_hz)
    assert tr.forward_power_w()[-1] == pytest.approx(want, rel=1e-3)
    weak = make_loop(RFC, s, QL, 1000.0, amplifier_max_w=0.8 * want)
    tr = fp.exact_response(np.r_[0.0, np.full(3000, det_hz)], weak)
    lfd = -2 * math.pi * k_l * (RFC.v_acc_v / 1e6) ** 2

    def gap(r):
        return r - weak.u_max / abs(1 - 1j * (2 * math.pi * det_hz + lfd * (r * r - 1)) / weak.w_half)

    r = brentq(gap, 0.1, 1.0)
    assert 1.0 + tr.out[-1, kernel.AMPLITUDE] == pytest.approx(r, rel=1e-3)
    # and not the field without Lorentz detuning: the effect is resolved
    assert abs(r - float(cav.saturated_field(weak.u_max, 2 * math.pi * det_hz, weak.w_half))) > 0.01
