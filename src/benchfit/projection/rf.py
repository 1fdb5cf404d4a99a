"""RF consequences of a maximum detuning (NOTES section 4; paper Sec. V).

The loaded bandwidth must cover the maximum detuning with a margin, f_r / (2 Q_L) >=
df_max (1 + margin); "loaded bandwidth" is the full width f_r / Q_L. Forward power with
coupling beta = Q0 / Q_ext, Q_L = Q0 / (1 + beta), no beam loading, at detuning df:

    P_f = V_acc^2 (1 + beta)^2 / (4 beta (R/Q) Q0) * (1 + (2 Q_L df / f_r)^2),

with Q0 (R/Q) = V_acc^2 / P_cavity. For beta >> 1, P_f ~ V_acc^2 / (4 (R/Q) Q_L) on tune and
twice that at the bandwidth edge.
"""

import numpy as np

from benchfit.errors import ParameterError
from benchfit.model.validation import check_nonnegative, check_positive, scalar_or_array


def q0_from_cavity_power(v_acc_v, p_cavity_w, r_over_q_ohm):
    """Q0 = V_acc^2 / (P_cavity R/Q)."""
    v = check_positive("v_acc_v", v_acc_v)
    return scalar_or_array(v**2 / (check_positive("p_cavity_w", p_cavity_w) * check_positive("r_over_q", r_over_q_ohm)))


def q0_of(cavity_settings):
    """Q0 of a validated ``cavity:`` section: its ``q0``, else from ``p_cavity_w`` at ``v_acc_v``."""
    c = cavity_settings
    if c["q0"] is not None:
        return float(c["q0"])
    return float(q0_from_cavity_power(c["v_acc_v"], c["p_cavity_w"], c["r_over_q_ohm"]))


def required_bandwidth_hz(max_detuning_hz, margin):
    """Full loaded bandwidth whose half-width covers df_max (1 + margin)."""
    df = check_nonnegative("max_detuning_hz", max_detuning_hz)
    m = check_nonnegative("margin", margin)
    return scalar_or_array(2.0 * df * (1.0 + m))


def loaded_q_for_bandwidth(f_r_hz, bandwidth_hz):
    """Q_L = f_r / bandwidth (full width)."""
    return scalar_or_array(check_positive("f_r_hz", f_r_hz) / check_positive("bandwidth_hz", bandwidth_hz))


def coupling_beta(q0, loaded_q):
    """beta = Q0/Q_L - 1 (Q_L = Q0/(1 + beta)); must be > 0 (Q_L < Q0)."""
    q0 = check_positive("q0", q0)
    ql = check_positive("loaded_q", loaded_q)
    beta = q0 / ql - 1.0
    if np.any(beta <= 0):
        raise ParameterError(f"loaded Q {loaded_q!r} must be below Q0 {q0!r}")
    return scalar_or_array(beta)


def forward_power_w(v_acc_v, r_over_q_ohm, q0, loaded_q, f_r_hz, detuning_hz=0.0):
    """Forward power at a detuning, the full beta formula (no beam loading)."""
    beta = coupling_beta(q0, loaded_q)
    v = check_positive("v_acc_v", v_acc_v)
    det = np.asarray(detuning_hz, dtype=float)
    base = v**2 * (1.0 + beta) ** 2 / (4.0 * beta * check_positive("r_over_q", r_over_q_ohm) * q0)
    return scalar_or_array(base * (1.0 + (2.0 * loaded_q * det / f_r_hz) ** 2))


def cold_frequency_hz(f_room_hz, youngs_modulus_ratio):
    """Mechanical frequency at 4.2 K from a room-temperature value: f sqrt(E_4K / E_RT)."""
    ratio = check_positive("E ratio", youngs_modulus_ratio)
    return scalar_or_array(check_positive("f_room_hz", f_room_hz) * np.sqrt(ratio))
