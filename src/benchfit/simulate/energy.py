"""Energy balance over one steady cycle: drive work = viscous + friction dissipation.

A check of the exact solver that does not depend on the analytic model: over a periodic
orbit the stored energy returns to its value, so the work of q cos(Omega t) on u' must equal
int (2 xi1 u'^2 + 2 xi2 sqrt(eps p) y'^2) dt + int f_N (u' - y') dt (Eq. 2). Each segment is
smooth, so Gauss-Legendre quadrature per segment is accurate to rounding.
"""

import math
from dataclasses import dataclass

import numpy as np

from benchfit.simulate.oned import System1D
from benchfit.simulate.pieces import SystemParams
from benchfit.simulate.trajectory import STICK

_NODES, _WEIGHTS = np.polynomial.legendre.leggauss(24)


@dataclass(frozen=True)
class CycleEnergy:
    drive_work: float
    viscous: float
    friction: float

    @property
    def imbalance(self):
        """|work - dissipation| / work."""
        return abs(self.drive_work - self.viscous - self.friction) / abs(self.drive_work)


def cycle_energy(eps, p, xi1, xi2, q, omega, state0, t_section):
    """Energy terms over one period from a steady state's section state."""
    prm = SystemParams(eps, p, xi1, xi2, q, omega)
    system = System1D(prm)
    run = system.propagate(t_section, np.asarray(state0, dtype=float), t_section + prm.period)
    work = visc = fric = 0.0
    for seg in run.segments:
        if seg.h <= 0:
            continue
        tau = 0.5 * seg.h * (_NODES + 1.0)
        w = 0.5 * seg.h * _WEIGHTS
        x = seg.states(tau)
        t = seg.t0 + tau
        u_dot, y_dot = x[:, 1], x[:, 3]
        work += float(np.sum(w * q * np.cos(omega * t) * u_dot))
        visc += float(np.sum(w * (2 * xi1 * u_dot**2 + prm.c2 * y_dot**2)))
        if seg.mode != STICK:
            fric += float(np.sum(w * seg.mode * (u_dot - y_dot)))
    return CycleEnergy(work, visc, fric)


def slip_work_fraction(energy: CycleEnergy):
    """Share of the drive work that friction dissipates."""
    return energy.friction / energy.drive_work if energy.drive_work else math.nan
