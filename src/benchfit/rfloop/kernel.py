"""The RF loop in the time domain, stepped exactly: the ground truth every fast path is checked against.

Each loop step (dt = 1 / loop rate) holds the drive u and the detuning constant (the mechanical detuning linearly
interpolated between its samples, taken at the step's midpoint), so the envelope equation of
:mod:`benchfit.rfloop.cavity` is linear with constant coefficients over the step and is solved exactly:

    V_{n+1} = E V_n + (1 - E) u / (1 - i delta_omega / omega_half),     E = exp(-(omega_half - i delta_omega) dt).

The controller at step n reads the field of d steps before (the loop delay rounded to whole steps), forms the
error e = 1 - V_{n-d}, and drives u = 1 + K_p e + I with I += K_i dt e; the amplifier clips |u| at u_max and,
while it does, the integrator holds (conditional integration: no wind-up). Lorentz-force detuning, when given,
adds lfd (|V|^2 - 1) rad/s to the detuning (quasi-static: the tuner holds the set point on tune, the change with
the field's amplitude acts at once; the field at the step's start).

Outputs, for every detuning sample interval k (the m loop steps from sample k to k+1): the phase error (rad) and
amplitude error (relative) at its start, their largest magnitudes within it, |u|^2 at its start, its largest and
its sum over the steps, how many steps the amplifier clipped, and the drive's quadrature Im u at its start. (A phase
beyond 90 degrees within an interval is recorded as 180: beyond any lock limit.) The loop runs uncompiled with
``BENCHFIT_PURE_PYTHON=1`` (slowly: it is for reading, and for short tests).
"""

import math
import os

try:
    import numba
except ImportError:  # pragma: no cover
    numba = None

if numba is not None:
    from benchfit.simulate import kernel_cache

    kernel_cache.configure(numba)

#: output columns, per detuning sample interval
PHASE, AMPLITUDE, PHASE_MAX, AMPLITUDE_MAX, POWER, POWER_MAX, POWER_SUM, SATURATED, QUADRATURE = range(9)
N_OUT = 9


def _njit(f):
    if numba is None or os.environ.get("BENCHFIT_PURE_PYTHON"):
        return f
    return numba.njit(cache=True, nogil=True)(f)


@_njit
def run_loop(det, k0, k1, m, dt, w_half, kp, ki, d, u_max, lfd, state, ring, step0, out):
    """Step the loop over detuning sample intervals k0 .. k1 - 1 (``det`` in rad/s, m loop steps per interval).

    ``state``: complex [V, I], updated in place; ``ring``: complex, the last d + 1 fields (ring[n % (d + 1)] = V_n),
    updated in place; ``step0``: the global index of the first step (the ring's position). ``out``: float
    (k1 - k0, N_OUT), filled. Returns the global index of the step after the last."""
    n_det = det.shape[0]
    length = d + 1
    v = state[0]
    integ = state[1]
    n = step0
    a = math.exp(-w_half * dt)
    u_max2 = u_max * u_max
    wpos = n % length  # ring[wpos] gets V_n; ring[rpos] holds V_{n-d}
    for k in range(k0, k1):
        row = k - k0
        d0 = det[k]
        slope = det[k + 1] - d0 if k + 1 < n_det else 0.0
        tan_max = 0.0  # the phase's largest |tan| within the interval (|arg| beyond 90 degrees: infinite)
        r2_max = 0.0
        r2_min = math.inf
        p_max = 0.0
        p_sum = 0.0
        n_sat = 0
        for j in range(m):
            ring[wpos] = v
            wpos += 1
            if wpos == length:
                wpos = 0
            meas = ring[wpos]
            err = 1.0 - meas
            trial = integ + ki * dt * err
            u = 1.0 + kp * err + trial
            mag2 = u.real * u.real + u.imag * u.imag
            if mag2 > u_max2:
                u = u * (u_max / math.sqrt(mag2))
                mag2 = u_max2
                n_sat += 1
            else:
                integ = trial
            r2 = v.real * v.real + v.imag * v.imag
            if j == 0:
                out[row, 0] = math.atan2(v.imag, v.real)
                out[row, 1] = math.sqrt(r2) - 1.0
                out[row, 4] = mag2
                out[row, 8] = u.imag
            if v.real > 0.0:
                tq = abs(v.imag) / v.real
                if tq > tan_max:
                    tan_max = tq
            else:
                tan_max = math.inf
            if r2 > r2_max:
                r2_max = r2
            if r2 < r2_min:
                r2_min = r2
            if mag2 > p_max:
                p_max = mag2
            p_sum += mag2
            dw = d0 + slope * ((j + 0.5) / m) + lfd * (r2 - 1.0)
            theta = dw * dt
            if abs(theta) < 0.05:  # the series to theta^9: exact in double precision there, and cheaper
                t2 = theta * theta
                c = 1.0 - t2 / 2.0 * (1.0 - t2 / 12.0 * (1.0 - t2 / 30.0 * (1.0 - t2 / 56.0)))
                sn = theta * (1.0 - t2 / 6.0 * (1.0 - t2 / 20.0 * (1.0 - t2 / 42.0 * (1.0 - t2 / 72.0))))
            else:
                c = math.cos(theta)
                sn = math.sin(theta)
            er = a * c
            ei = a * sn
            # (1 - E) / (1 - i dw / omega_half), in real arithmetic
            x = dw / w_half
            den = 1.0 / (1.0 + x * x)
            gr = ((1.0 - er) + ei * x) * den
            gi = ((1.0 - er) * x - ei) * den
            vr = er * v.real - ei * v.imag + gr * u.real - gi * u.imag
            vi = er * v.imag + ei * v.real + gr * u.imag + gi * u.real
            v = complex(vr, vi)
            n += 1
        out[row, 2] = math.atan(tan_max) if tan_max < math.inf else math.pi
        out[row, 3] = max(math.sqrt(r2_max) - 1.0, 1.0 - math.sqrt(r2_min))
        out[row, 5] = p_max
        out[row, 6] = p_sum
        out[row, 7] = n_sat
    state[0] = v
    state[1] = integ
    return n
