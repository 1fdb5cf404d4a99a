"""The accelerating mode in baseband and the linear loop around it: closed forms (NOTES section 10, paper Sec. V).

The field envelope V (complex, in the generator's frame, in units of the set point V_acc) obeys

    dV/dt = -(omega_half - i delta_omega(t)) V + omega_half u(t),        omega_half = omega_0 / (2 Q_L),

where u is the drive: the field the forward wave alone would hold on tune, also in units of V_acc. In steady state
V = u / (1 - i delta_omega / omega_half), so the drive needed to hold V_acc is |u|^2 = 1 + (delta_f / f_half)^2
and the forward power is P_f = |u|^2 P_1 with

    P_1 = V_acc^2 (1 + beta) / (4 beta (R/Q) Q_L),     beta = Q0 / Q_L - 1,

which is `projection/rf.py`'s forward power (the paper's Sec. V relation) at zero detuning: the two agree at any
detuning by construction, and the loop simulation is tested against them.

The loop: the measured field, delayed by the loop latency tau, against the set point 1; a PI controller on the
complex error e = 1 - V(t - tau), u = 1 + K_p e + K_i integral(e dt) (feed-forward at the set point); the amplifier
clips |u| at sqrt(P_max / P_1). Linearised about the set point (V = 1 + i phi, small phase error phi), the phase
error follows the detuning through

    phi(s) / delta_omega(s) = 1 / (s + omega_half (1 + C(s) e^{-s tau})),      C(s) = K_p + K_i / s,

the loop's error transfer function (continuous time), and the drive's imaginary part w = Im u through
w = (phi' + omega_half phi - delta_omega) / omega_half. The same in discrete time, exact for the stepping in
:mod:`benchfit.rfloop.kernel` (drive held over each step, delay d whole steps), is :func:`phase_transfer_discrete`.
"""

import math

import numpy as np

from benchfit.model.validation import check_nonnegative, check_positive, scalar_or_array
from benchfit.projection import rf


def half_bandwidth_rad_s(f_r_hz, loaded_q):
    """omega_half = omega_0 / (2 Q_L) = pi f_r / Q_L (rad/s)."""
    return scalar_or_array(math.pi * check_positive("f_r_hz", f_r_hz) / check_positive("loaded_q", loaded_q))


def unit_power_w(v_acc_v, r_over_q_ohm, q0, loaded_q):
    """P_1, the forward power of the drive |u| = 1 (the power that holds V_acc on tune)."""
    beta = rf.coupling_beta(q0, loaded_q)
    return scalar_or_array(check_positive("v_acc_v", v_acc_v) ** 2 * (1.0 + beta)
                           / (4.0 * beta * check_positive("r_over_q", r_over_q_ohm) * loaded_q))


def cavity_dissipation_w(v_acc_v, r_over_q_ohm, q0):
    """The power the cavity walls take at V_acc: V^2 / ((R/Q) Q0); no amplifier below it can hold the field."""
    return float(check_positive("v_acc_v", v_acc_v) ** 2 / (check_positive("r_over_q", r_over_q_ohm)
                                                            * check_positive("q0", q0)))


def steady_field(drive, detuning_rad_s, w_half):
    """The field a constant drive holds at a constant detuning: u / (1 - i delta_omega / omega_half)."""
    return np.asarray(drive) / (1.0 - 1j * np.asarray(detuning_rad_s) / check_positive("w_half", w_half))


def drive_needed(detuning_rad_s, w_half):
    """The drive that holds the set point (V = 1) at a constant detuning: 1 - i delta_omega / omega_half."""
    return 1.0 - 1j * np.asarray(detuning_rad_s, dtype=float) / check_positive("w_half", w_half)


def saturated_field(u_max, detuning_rad_s, w_half):
    """|V| the largest drive holds at a constant detuning: u_max / |1 - i delta_omega / omega_half|."""
    return np.abs(steady_field(check_nonnegative("u_max", u_max), detuning_rad_s, w_half))


def phase_transfer(f_hz, w_half, kp, ki, delay_s):
    """phi / delta_omega of the linearised loop in continuous time (rad per rad/s), at frequencies f_hz."""
    s = 2j * math.pi * np.asarray(f_hz, dtype=float)
    zero = s == 0
    s_safe = np.where(zero, 1.0, s)
    c = kp + ki / s_safe
    h = 1.0 / (s + w_half * (1.0 + c * np.exp(-s * delay_s)))
    # at f = 0 the integral term holds the set point exactly (phi = 0); without one, phi = 1 / (omega_half (1 + K_p))
    return np.where(zero, 0.0 if ki > 0 else 1.0 / (w_half * (1.0 + kp)), h)


def phase_transfer_discrete(f_hz, w_half, kp, ki, dt, delay_steps):
    """phi / delta_omega of the linearised discrete loop of :mod:`benchfit.rfloop.kernel` at frequencies f_hz.

    phi_{n+1} = a phi_n + (1 - a)(delta_omega_n / omega_half + w_n), a = exp(-omega_half dt), and
    w_n = -z^{-d} (K_p + K_i dt z / (z - 1)) phi_n: so phi / delta_omega = ((1 - a) / omega_half) /
    (z - a + (1 - a) z^{-d} (K_p + K_i dt z / (z - 1))), z = exp(i omega dt)."""
    z = np.exp(2j * math.pi * np.asarray(f_hz, dtype=float) * dt)
    a = math.exp(-w_half * dt)
    with np.errstate(divide="ignore", invalid="ignore"):
        c = kp + (ki * dt * z / (z - 1.0) if ki > 0 else 0.0)
        h = ((1.0 - a) / w_half) / (z - a + (1.0 - a) * z ** (-delay_steps) * c)
    return np.where(np.isfinite(h), h, 0.0)


def drive_transfer_discrete(f_hz, w_half, kp, ki, dt, delay_steps):
    """w / delta_omega (w = Im u, the drive's quadrature) of the same discrete loop:
    (z - a) / (1 - a) H - 1 / omega_half."""
    z = np.exp(2j * math.pi * np.asarray(f_hz, dtype=float) * dt)
    a = math.exp(-w_half * dt)
    return (z - a) / (1.0 - a) * phase_transfer_discrete(f_hz, w_half, kp, ki, dt, delay_steps) - 1.0 / w_half


def characteristic_roots(w_half, kp, ki, dt, delay_steps):
    """The closed loop's poles in z: roots of z^d (z - 1)(z - a) + (1 - a)(K_p (z - 1) + K_i dt z) (K_i > 0), or of
    z^d (z - a) + (1 - a) K_p (K_i = 0). The loop is stable when every root lies inside the unit circle."""
    a = math.exp(-w_half * dt)
    d = int(delay_steps)
    if ki > 0:
        poly = np.zeros(d + 3)
        poly[:3] = np.polymul([1.0, -1.0], [1.0, -a])  # z^d (z-1)(z-a): leading coefficients, then zeros
        poly[-2:] += (1.0 - a) * np.array([kp + ki * dt, -kp])
    else:
        poly = np.zeros(d + 2)
        poly[:2] = [1.0, -a]
        poly[-1] += (1.0 - a) * kp
    return np.roots(poly)


def loop_is_stable(w_half, kp, ki, dt, delay_steps, margin=1e-9):
    """Whether every closed-loop pole lies inside the unit circle (by ``margin``)."""
    return bool(np.all(np.abs(characteristic_roots(w_half, kp, ki, dt, delay_steps)) < 1.0 - margin))
