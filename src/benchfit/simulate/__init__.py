"""Exact stick-slip time-domain simulation of Eq. (2) (1D) and Eq. (11) (2D).

- :func:`steady_state`: periodic response at (q, Omega) by shooting on the exact period map
- :func:`peak_over_frequency`, :func:`master_curve`: the bench's resonance-tracking reading
- :func:`transient`: 1D time series from rest; :class:`System2D` for 2D paths
- :func:`circular_steady_state`, :func:`circular_peak`: 2D equal drives, closed form
- :func:`simulate_tanh`: the regularised-friction baseline (comparison only)

Every result records the friction law that produced it.
"""

from benchfit.simulate.master import master_curve
from benchfit.simulate.regularized import simulate_tanh
from benchfit.simulate.steady import FRICTION_LAW, SteadyState, steady_state
from benchfit.simulate.sweep import (
    PeakResponse,
    drive_sweep_at_frequency,
    frequency_sweep,
    peak_over_frequency,
)
from benchfit.simulate.transient import Transient1D, transient
from benchfit.simulate.twod import (
    CircularSteadyState,
    System2D,
    circular_initial_state,
    circular_peak,
    circular_steady_state,
)

__all__ = [
    "FRICTION_LAW",
    "CircularSteadyState",
    "PeakResponse",
    "SteadyState",
    "System2D",
    "Transient1D",
    "circular_initial_state",
    "circular_peak",
    "circular_steady_state",
    "drive_sweep_at_frequency",
    "frequency_sweep",
    "master_curve",
    "peak_over_frequency",
    "simulate_tanh",
    "steady_state",
    "transient",
]
