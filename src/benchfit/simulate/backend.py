"""Which solver propagates a 1D system: the compiled kernel when numba is there, else the reference.

Like scipy's ``optimize/_root.py``, this module dispatches and the solvers stay apart:
:mod:`benchfit.simulate.oned` (the readable event-driven reference loop) and
:mod:`benchfit.simulate.fast` (the same loop compiled with numba) import neither each other nor
this module. ``BENCHFIT_PURE_PYTHON=1`` selects the reference everywhere.
"""

import os

from benchfit.simulate import fast
from benchfit.simulate.trajectory import STICK


def name():
    """"compiled" or "reference": the backend :func:`propagate` uses now."""
    return "compiled" if fast.available() and not os.environ.get("BENCHFIT_PURE_PYTHON") else "reference"


def propagate(system, t0, x0, t_end, mode=None, jacobian=False, segments=True):
    """Propagate ``system`` (a :class:`~benchfit.simulate.oned.System1D`) from (t0, x0) to t_end exactly.

    Returns a :class:`~benchfit.simulate.trajectory.Propagation`; ``segments=False`` lets the compiled
    backend skip building the segment list (a period map needs only the end state and Jacobian).
    """
    if name() == "compiled":
        budget = max(fast.MAX_SEGMENTS, int(8 * (t_end - t0) / system.prm.period))
        return fast.propagate_fast(system, t0, x0, t_end, mode=mode, jacobian=jacobian, segments=segments,
                                   max_segments=budget)
    return system.propagate(t0, x0, t_end, mode=mode, jacobian=jacobian)


__all__ = ["STICK", "name", "propagate"]
