"""benchfit's exact elastic-contact peak responses against an integrator that shares no code with them
(tests/jenkins_reference.py: fixed trapezoidal steps, the return mapping, settling swept upwards as a bench does).

The case is the campaign of the kappa_contact = 5 reproduction (eps 0.08, p 0.33, xi1 0.001389, xi2 0.007): its
curve has a knee just above the slip onset, a second peak over frequency that overtakes the first near q = 0.2
(the peak's frequency jumps from 1.118 to 1.109 and back), and the large-motion branch past 4/pi.
"""

import numpy as np
import pytest

from benchfit.simulate import peak_over_frequency
from tests.jenkins_reference import peak, stuck_modes

SHAPE = (0.08, 0.33, 0.001389, 0.007)
KAPPA = 5.0


def _linear_peak(shape, kappa, q):
    """The stuck system's largest |u| over frequency from its own frequency response (a fine grid, then a
    parabola): the contact a spring kappa, no friction limit."""
    eps, p, xi1, xi2 = shape
    K = np.array([[1 + kappa, -kappa], [-kappa, p + kappa]])
    C = np.diag([2 * xi1, 2 * xi2 * np.sqrt(eps * p)])
    M = np.diag([1.0, eps])
    om0 = stuck_modes(shape, kappa)[0]
    oms = np.linspace(om0 * 0.98, om0 * 1.02, 40001)
    amp = np.array([abs(np.linalg.solve(K + 1j * w * C - w**2 * M, [q, 0.0])[0]) for w in oms])
    return float(amp.max())


def test_the_reference_integrator_reproduces_the_stuck_frequency_response():
    """Below the slip onset the reference is the linear stuck system: its settled peak equals the peak of that
    system's own frequency response (no friction limit reached)."""
    q = 0.01
    a_ref, _ = peak(SHAPE, KAPPA, q)
    assert a_ref == pytest.approx(_linear_peak(SHAPE, KAPPA, q), rel=2e-5)


@pytest.mark.parametrize("q, rel", [
    (0.0301, 1e-3),  # the knee just above the slip onset
    (0.0384, 5e-4),
    (0.163, 5e-4),  # on the first peak, just before the second overtakes it
    (0.208, 3e-3),  # on the second peak (the contact mode's resonance: 512 steps a period leave 0.23 %)
    (0.265, 5e-4),  # back on the first
    (0.696, 5e-4),
    (1.435, 1e-3),  # the large-motion branch past 4/pi
])
def test_benchfit_elastic_peaks_agree_with_the_independent_integrator(q, rel):
    a_ref, om_ref = peak(SHAPE, KAPPA, q)
    r = peak_over_frequency(*SHAPE, q, kappa_contact=KAPPA)
    assert r.converged
    assert r.amplitude == pytest.approx(a_ref, rel=rel), (q, r.amplitude, a_ref, r.omega, om_ref)
    assert r.omega == pytest.approx(om_ref, abs=3e-3)


def test_the_second_peak_is_where_both_integrators_put_it():
    """Where the second peak overtakes (q = 0.208) the two differ most; halving the reference's step brings it
    towards benchfit's exact event-driven value (the trapezoidal rule's error falls as the step squared)."""
    import tests.jenkins_reference as ref

    r = peak_over_frequency(*SHAPE, 0.208, kappa_contact=KAPPA)
    coarse = peak(SHAPE, KAPPA, 0.208)[0]
    steps = ref.STEPS
    try:
        ref.STEPS = 2 * steps
        fine = peak(SHAPE, KAPPA, 0.208)[0]
    finally:
        ref.STEPS = steps
    assert abs(fine / r.amplitude - 1) < 0.5 * abs(coarse / r.amplitude - 1), (coarse, fine, r.amplitude)
