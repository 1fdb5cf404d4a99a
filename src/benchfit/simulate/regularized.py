"""A regularised friction law, f_N = tanh(w_rel / v_reg), integrated with scipy ``solve_ivp``.

Not used for any result benchfit reports as exact: it is the comparison baseline of the
benchmarks (how a general-purpose integrator fares) and a cross-check of the exact solver.
Its results carry ``friction_law = "tanh-regularised (v_reg=...)"``.
"""

import math
from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp


@dataclass(frozen=True)
class RegularisedRun:
    t: np.ndarray
    u: np.ndarray
    y: np.ndarray
    amplitude: float  # first harmonic of u over the last period
    friction_law: str


def simulate_tanh(eps, p, xi1, xi2, q, omega, n_periods, v_reg=1e-3, rtol=1e-8, atol=1e-10,
                  method="LSODA", points_per_period=64):
    """Integrate Eq. (2) from rest for ``n_periods`` with tanh friction; first harmonic at the end."""
    c2 = 2.0 * xi2 * math.sqrt(eps * p)

    def rhs(t, z):
        u, v, y, w = z
        f = math.tanh((v - w) / v_reg)
        return (v, q * math.cos(omega * t) - 2 * xi1 * v - u - f, w, (f - c2 * w - p * y) / eps)

    period = 2 * math.pi / omega
    t_end = n_periods * period
    t_eval = np.linspace(t_end - period, t_end, points_per_period + 1)
    sol = solve_ivp(rhs, (0.0, t_end), [0.0, 0.0, 0.0, 0.0], method=method, rtol=rtol, atol=atol,
                    t_eval=t_eval)
    u = sol.y[0]
    ph = np.exp(-1j * omega * sol.t[:-1])
    c = 2.0 * np.mean(u[:-1] * ph)
    return RegularisedRun(t=sol.t, u=u, y=sol.y[2], amplitude=float(abs(c)),
                          friction_law=f"tanh-regularised (v_reg={v_reg:g}, {method})")
