"""The mode fit earns its "reliable" (operation/excitation.py: assess_mode): no force is inferred from a spectrum
that does not show the mode the bench predicts.

The spectra are made here, in the frequency domain, from components whose densities are known exactly (white and
pink noise, narrow lines, second-order resonances), so that whether "a mode within the tolerance dominates" is a
property of the input, not of the code under test.
"""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from benchfit.errors import InputError
from benchfit.microphonics.analysis import check_mode_in_band, usable_band_hz
from benchfit.operation.excitation import MIN_PEAK_OVER_BACKGROUND, assess_mode, failed_checks, fit_mode

FS = 1000.0
SECONDS = 60.0
F_GUESS = 81.5  # where the bench puts the cold stuck mode (the example campaign's 81.54 Hz)
TOL = 0.1


def _gaussian_record(density, rng, seconds=SECONDS, fs=FS):
    """A stationary Gaussian record whose one-sided spectral density is ``density(f)`` (Hz^2/Hz): random Fourier
    coefficients of the right variance, transformed back."""
    n = int(seconds * fs)
    f = np.fft.rfftfreq(n, 1 / fs)
    s = np.zeros_like(f)
    s[1:] = density(f[1:])
    # one-sided density S: variance per bin S df, split over the real and imaginary parts
    amp = np.sqrt(s * (fs / n) / 2) * n
    z = amp * (rng.standard_normal(f.size) + 1j * rng.standard_normal(f.size))
    return np.fft.irfft(z, n)


def _resonance(f0, zeta, peak):
    """A second-order resonance of peak density ``peak`` at f0 (the shape the mode fit assumes)."""
    level = peak * (2 * zeta) ** 2
    return lambda f: level / ((1 - (f / f0) ** 2) ** 2 + (2 * zeta * f / f0) ** 2)


def _record(rng, white=0.0, pink=0.0, modes=(), lines=()):
    """A record of white and pink (1/f, Hz^2/Hz at 1 Hz) noise, resonances (f0, zeta, peak density) and
    sinusoidal lines (f, amplitude Hz)."""
    def density(f):
        s = white + pink / f
        for m in modes:
            s = s + _resonance(*m)(f)
        return s

    x = _gaussian_record(density, rng)
    t = np.arange(x.size) / FS
    for f, a in lines:
        x = x + a * np.sin(2 * math.pi * f * t + rng.uniform(0, 2 * math.pi))
    return x


def _accepted(x, f_guess=F_GUESS):
    mode = fit_mode(x, FS, f_guess)
    return mode, failed_checks(assess_mode(mode, f_guess, TOL))


def test_a_real_mode_on_a_noise_floor_is_accepted():
    """The example's cav1: a Q 41 mode at 81.5 Hz, 30 dB over a white floor."""
    rng = np.random.default_rng(1)
    x = _record(rng, white=1.7e-4, modes=[(81.53, 0.0122, 0.17)])
    mode, failed = _accepted(x)
    assert failed == []
    assert mode.f_mode_hz == pytest.approx(81.53, abs=3 * mode.f_mode_stderr_hz)
    assert mode.zeta == pytest.approx(0.0122, abs=3 * mode.zeta_stderr)


def test_white_noise_shows_no_mode():
    """The catalogue's first case: white noise at the example's rms. The fit finds a 'resonance' (it always
    does); the checks say it is not determined and does not stand out."""
    x = _record(np.random.default_rng(5), white=0.075**2 * 2 / FS * 1.0)
    _, failed = _accepted(x)
    assert any("dB over its background" in f for f in failed), failed
    assert any("%" in f and "at most 50" in f for f in failed), failed


def test_a_narrow_line_at_the_mode_is_not_a_mode():
    """A pump line at the predicted mode over a white floor: the fit's 'resonance' is as narrow as the window."""
    x = _record(np.random.default_rng(2), white=1e-4, lines=[(81.0, 0.5)])
    _, failed = _accepted(x)
    assert any("lines of" in f for f in failed), failed


def test_a_mode_far_from_the_bench_prediction_is_refused():
    x = _record(np.random.default_rng(3), white=1e-4, modes=[(65.0, 0.012, 0.2)])
    mode, failed = _accepted(x)
    assert any("from the cold stuck mode the bench predicts" in f for f in failed), (mode, failed)


def test_a_line_the_microphonics_stage_names_inside_the_mode_is_refused():
    rng = np.random.default_rng(4)
    x = _record(rng, white=1.7e-4, modes=[(81.53, 0.0122, 0.17)])
    mode = fit_mode(x, FS, F_GUESS)
    assert failed_checks(assess_mode(mode, F_GUESS, TOL)) == []
    failed = failed_checks(assess_mode(mode, F_GUESS, TOL, narrow_lines_hz=[81.6]))
    assert failed and "narrow line at 81.6" in failed[0]


def test_a_dead_channel_is_refused():
    with pytest.raises(InputError, match="dead channel"):
        fit_mode(np.full(60000, 0.25), FS, F_GUESS)


def test_a_mode_beyond_the_decimated_band_is_refused():
    """decimate: 5 on a 1 kHz record: 200 Hz, the anti-alias filter's edge at 80 Hz cuts into the 81.5 Hz mode."""
    assert usable_band_hz(200.0, 5) == pytest.approx(80.0)
    with pytest.raises(InputError, match="cav1: .*81.5 Hz.*filter's edge at 80 Hz.*decimate less"):
        check_mode_in_band("cav1", 81.5, TOL, 200.0, 5)
    check_mode_in_band("cav1", 81.5, TOL, 1000.0 / 3, 3)  # 133 Hz: the mode and its tolerance fit
    with pytest.raises(InputError, match="Nyquist frequency 50 Hz"):
        check_mode_in_band("cav1", 81.5, TOL, 100.0, 1)


# -- random spectra: "accepted" only where a mode within the tolerance dominates ---------------------------------

# f0 (half of them near the prediction, where the checks have to tell), zeta, log10 peak density
_mode = st.tuples(st.one_of(st.floats(40.0, 130.0), st.floats(0.9 * F_GUESS, 1.1 * F_GUESS)), st.floats(0.003, 0.06),
                  st.floats(-5.0, 0.0))
_line = st.tuples(st.floats(20.0, 200.0), st.floats(-2.0, 0.0))  # f, log10 amplitude (Hz)


def _dominant(modes, white, pink):
    """The resonances within the tolerance of the prediction (widened by their own half-width) whose density stands
    a factor MIN_PEAK_OVER_BACKGROUND / 3 over everything else at their peak: the input's own truth, with slack.

    Resonances that are all near the prediction count together: two modes a few hertz apart and as wide (a mode
    split in two directions) are fitted as one broader resonance, and that resonance is where the bench predicts."""
    near = [m for m in modes if abs(m[0] / F_GUESS - 1) <= TOL + m[1]]
    far = [m for m in modes if m not in near]
    out = []
    for f0, zeta, _ in near:
        rest = white + pink / f0 + sum(_resonance(*m)(f0) for m in far)
        if sum(_resonance(*m)(f0) for m in near) >= MIN_PEAK_OVER_BACKGROUND / 3 * rest:
            out.append((f0, zeta))
    return out


@settings(max_examples=60, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(white=st.floats(-6.0, -2.0), pink=st.one_of(st.just(None), st.floats(-5.0, -1.0)),
       modes=st.lists(_mode, max_size=3), lines=st.lists(_line, max_size=3), seed=st.integers(0, 2**16))
def test_reliable_only_where_a_mode_near_the_prediction_dominates(white, pink, modes, lines, seed):
    white, pink = 10.0**white, (0.0 if pink is None else 10.0**pink)
    modes = [(f0, zeta, 10.0**lp) for f0, zeta, lp in modes]
    x = _record(np.random.default_rng(seed), white=white, pink=pink, modes=modes,
                lines=[(f, 10.0**la) for f, la in lines])
    mode = fit_mode(x, FS, F_GUESS)
    # the lines the microphonics stage would name: the sinusoids (what spectrum_peaks calls a narrow line)
    if failed_checks(assess_mode(mode, F_GUESS, TOL, narrow_lines_hz=[f for f, _ in lines])):
        return
    dominant = _dominant(modes, white, pink)
    assert dominant, f"accepted {mode} with no dominant mode near {F_GUESS} Hz"
    # and the accepted mode is one of them
    assert any(abs(mode.f_mode_hz - f0) <= 2 * zeta * f0 + mode.resolution_hz for f0, zeta in dominant), (mode,
                                                                                                           dominant)
