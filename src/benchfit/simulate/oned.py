"""Event-driven exact propagation of the 1D stick-slip system (Eq. 2).

The motion is a chain of linear pieces (stick, slip +1, slip -1), each solved in closed form
(:mod:`benchfit.simulate.pieces`). Events are located on the closed-form event functions:

- slip -> stick when the relative velocity u' - y' reaches zero; the damper then sticks if
  the friction needed to hold it is within 1 (nondimensional mu N), else it slips back;
- stick -> slip when the required friction reaches +-1.

At stick -> slip the relative acceleration is zero and the relative velocity grows like
tau^2, so the search for the end of a slip starts past the start of the piece and never
re-sticks at once (no chattering). No friction regularisation is used anywhere.

This is the readable reference loop; :mod:`benchfit.simulate.fast` compiles the same loop and
:mod:`benchfit.simulate.backend` chooses between them.
"""

import math

import numpy as np

from benchfit.errors import ComputationError
from benchfit.simulate.pieces import StickPiece, SystemParams, first_crossing, refine_root, slip_piece
from benchfit.simulate.trajectory import GRID_PER_PERIOD, SEARCH_LEAD, STICK, Propagation, Segment

_REL_VELOCITY = np.array([0.0, 1.0, 0.0, -1.0])


class System1D:
    """The 1D system at fixed (eps, p, xi1, xi2, q, Omega), with its pieces built once."""

    def __init__(self, prm: SystemParams):
        self.prm = prm
        self.stick = StickPiece(prm)
        self.slip = {+1: slip_piece(prm, +1), -1: slip_piece(prm, -1)}
        dt = prm.period / GRID_PER_PERIOD
        self.stick.base.attach_grid(dt, GRID_PER_PERIOD, SEARCH_LEAD)
        for piece in self.slip.values():
            piece.attach_grid(dt, GRID_PER_PERIOD, SEARCH_LEAD)

    # -- fields and transitions -------------------------------------------------------
    def field(self, mode, x, t):
        if mode == STICK:
            return self.stick.field(x, t)
        return self.slip[mode].field(x, t)

    def mode_after_stop(self, x, t):
        """Mode once the relative velocity is zero: stick if friction can hold, else slip."""
        f = self.stick.required_friction(x, t)
        if abs(f) <= 1.0:
            return STICK
        return 1 if f > 0 else -1

    def initial_mode(self, x, t):
        vrel = x[1] - x[3]
        if vrel != 0.0:
            return 1 if vrel > 0 else -1
        return self.mode_after_stop(x, t)

    # -- one piece --------------------------------------------------------------------
    def _stick_piece(self, t, x, t_end):
        d = x[0] - x[2]
        piece = self.stick.piece(d)
        z0 = piece.modal(t, x[:2])
        fun = self.stick.friction_functional(piece, t, z0, d)
        hmax = t_end - t
        seg = Segment(STICK, t, hmax, piece, z0, d)
        bracket = first_crossing(fun, piece.search, hmax, lambda v: np.abs(v) >= 1.0)
        if bracket is None:
            return seg, None
        lo, hi = bracket
        sign = 1 if fun(hi) > 0 else -1
        if lo == 0.0 and abs(fun(0.0)) >= 1.0:
            seg.h = 0.0
        else:
            seg.h = refine_root(fun, lo, hi, target=float(sign))
        return seg, sign

    def _slip_piece(self, t, x, s, t_end):
        piece = self.slip[s]
        z0 = piece.modal(t, x)
        fun = piece.functional(t, z0, _REL_VELOCITY)
        hmax = t_end - t
        seg = Segment(s, t, hmax, piece, z0)
        bracket = first_crossing(fun, piece.search, hmax, lambda v: v * s <= 0.0, lead=True)
        if bracket is None:
            return seg, False
        lo, hi = bracket
        if lo == 0.0:
            # a slip that ends before the first lead point: step down towards the start
            lo = hi * 1e-3
            while lo > 1e-14 and fun(lo) * s <= 0.0:
                lo *= 1e-3
            if fun(lo) * s <= 0.0:
                seg.h = 0.0
                return seg, True
        seg.h = refine_root(fun, lo, hi)
        return seg, True

    # -- trajectories -----------------------------------------------------------------
    def propagate(self, t0, x0, t_end, mode=None, jacobian=False, max_events=100_000):
        """Propagate from (t0, x0) to t_end exactly; return a :class:`Propagation`.

        ``mode`` is the mode at t0 (inferred from the state when None). With
        ``jacobian=True`` the derivative of the end state with respect to x0 is
        accumulated from the exact flows and the saltation matrices of the events.
        """
        x = np.array(x0, dtype=float)
        t = float(t0)
        if mode is None:
            mode = self.initial_mode(x, t)
        if mode == STICK:
            x[3] = x[1]
        J = np.eye(4) if jacobian else None
        segments = []
        n_events = 0
        while t < t_end:
            if n_events >= max_events:
                raise ComputationError(f"more than {max_events} stick-slip events before t = {t_end}")
            if mode == STICK:
                seg, sign = self._stick_piece(t, x, t_end)
            else:
                seg, stopped = self._slip_piece(t, x, mode, t_end)
                sign = stopped
            segments.append(seg)
            x_new = seg.states(seg.h)
            t_new = seg.t0 + seg.h
            if jacobian:
                flow = self.stick.flow_matrix(seg.h) if mode == STICK else seg.piece.flow_matrix(seg.h)
                J = flow @ J
            if not sign:  # reached t_end inside the piece
                x, t = x_new, t_end
                break
            n_events += 1
            if mode == STICK:
                new_mode = sign
                # fields agree at stick -> slip (friction equals +-1): saltation is identity
            else:
                x_new[3] = x_new[1]
                new_mode = self.mode_after_stop(x_new, t_new)
                if jacobian:
                    f_minus = self.field(mode, x_new, t_new)
                    f_plus = self.field(new_mode, x_new, t_new)
                    denom = _REL_VELOCITY @ f_minus
                    if denom != 0.0:
                        J = (np.eye(4) + np.outer(f_plus - f_minus, _REL_VELOCITY) / denom) @ J
            x, t, mode = x_new, t_new, new_mode
        return Propagation(x=x, mode=mode, t=t, segments=segments, jacobian=J, n_events=n_events)


def first_harmonic(segments, omega, t_start, period, component=0):
    """Complex first-harmonic coefficient (2/T) int u e^{-i Omega t} dt over the segments."""
    total = 0.0 + 0.0j
    for seg in segments:
        total += _segment_harmonic(seg, omega, component)
    return 2.0 * total / period


def _segment_harmonic(seg, omega, component):
    piece = seg.piece
    c = component if seg.mode != STICK else {0: 0, 1: 1, 2: 0, 3: 1}[component]
    t0, h = seg.t0, seg.h
    if h <= 0.0:
        return 0.0j
    X = piece.X[c]
    xs = piece.xs[c]
    if seg.mode == STICK and component == 2:
        xs = xs - seg.d
    e0 = np.exp(-1j * omega * t0)
    e1 = np.exp(-1j * omega * (t0 + h))
    osc = 0.5 * X * h + 0.5 * np.conj(X) * (e1**2 - e0**2) / (-2j * omega)
    const = xs * (e1 - e0) / (-1j * omega)
    lam = piece.lam
    coeff = piece.V[c] * seg.z0
    trans = np.sum(coeff * e0 * np.expm1((lam - 1j * omega) * h) / (lam - 1j * omega))
    return complex(osc + const + trans)


def sample(segments, points_per_period, period):
    """Times and states sampled along segments, about ``points_per_period`` per period."""
    ts, xs = [], []
    for seg in segments:
        n = max(2, math.ceil(points_per_period * seg.h / period) + 1)
        tau = np.linspace(0.0, seg.h, n)
        ts.append(seg.t0 + tau)
        xs.append(seg.states(tau))
    return np.concatenate(ts), np.concatenate(xs)
