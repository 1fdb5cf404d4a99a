"""What a 1D propagation returns, whichever backend computed it (:mod:`benchfit.simulate.backend`).

The reference loop (:mod:`benchfit.simulate.oned`) and the compiled kernel
(:mod:`benchfit.simulate.fast`) both build these; neither imports the other.
"""

from dataclasses import dataclass, field

import numpy as np

STICK = 0
#: uniform search-grid points per drive period for the event search (both backends)
GRID_PER_PERIOD = 64
#: the geometric lead-in of every piece's event search, in units of the uniform step (to catch short slips that
#: start tangentially)
SEARCH_LEAD = np.array([1e-4, 1e-3, 1e-2, 0.05, 0.2, 0.5])


@dataclass
class Segment:
    """One linear piece of a trajectory: mode, start time, duration and its exact solution."""

    mode: int  # 0 stick, +1 / -1 slip direction
    t0: float
    h: float
    piece: object
    z0: np.ndarray
    d: float = 0.0  # stick offset u - y

    def states(self, tau):
        """Full states (u, u', y, y') at times t0 + tau (rows)."""
        x = self.piece.state(self.t0, self.z0, tau)
        if self.mode != STICK:
            return x
        u, v = x[..., 0], x[..., 1]
        return np.stack([u, v, u - self.d, v], axis=-1)


@dataclass
class Propagation:
    """Result of a propagation: end state and mode, the segments, optionally the Jacobian."""

    x: np.ndarray
    mode: int
    t: float
    segments: list = field(default_factory=list)
    jacobian: np.ndarray | None = None
    n_events: int = 0
