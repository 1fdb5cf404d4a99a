"""Transient time series of the 1D system from rest (Figs. 6 left and 7)."""

from dataclasses import dataclass

import numpy as np

from benchfit.model.validation import check_nonnegative, check_params, check_positive
from benchfit.simulate import backend
from benchfit.simulate.oned import System1D, sample
from benchfit.simulate.pieces import SystemParams
from benchfit.simulate.steady import FRICTION_LAW
from benchfit.simulate.trajectory import STICK


@dataclass(frozen=True)
class Transient1D:
    """t, u, y and the offset u - y; ``slipping`` per sample; the envelope per period."""

    t: np.ndarray
    u: np.ndarray
    y: np.ndarray
    slipping: np.ndarray
    envelope_t: np.ndarray
    envelope: np.ndarray
    n_events: int
    friction_law: str = FRICTION_LAW

    @property
    def offset(self):
        return self.u - self.y


def transient(eps, p, xi1, xi2, q, omega, n_periods, points_per_period=64):
    """Exact response from rest over ``n_periods`` drive periods."""
    check_params(eps, p, xi1, xi2)
    check_nonnegative("q", q)
    check_positive("omega", omega)
    prm = SystemParams(eps, p, xi1, xi2, q, omega)
    system = System1D(prm)
    run = backend.propagate(system, 0.0, np.zeros(4), n_periods * prm.period)
    t, x = sample(run.segments, points_per_period, prm.period)
    slipping = np.concatenate([
        np.full(max(2, int(np.ceil(points_per_period * s.h / prm.period)) + 1), s.mode != STICK)
        for s in run.segments
    ])
    k = np.floor(t / prm.period).astype(int)
    env = np.array([np.abs(x[k == i, 0]).max() for i in range(n_periods) if np.any(k == i)])
    env_t = (np.arange(env.size) + 0.5) * prm.period
    return Transient1D(t=t, u=x[:, 0], y=x[:, 2], slipping=slipping, envelope_t=env_t, envelope=env,
                       n_events=run.n_events)
