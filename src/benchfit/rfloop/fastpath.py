"""The loop's response to a detuning record, two ways with one contract: exactly, and fast.

:func:`exact_response` steps the whole record with :func:`benchfit.rfloop.kernel.run_loop` (at 100 kHz a 60 s
record is 6e6 steps: the ground truth). :func:`fast_response` takes the linearised loop where the amplifier has
headroom: the phase error and the drive quadrature are the detuning convolved with the loop's impulse response
(:func:`impulse_response`, the exact kernel's own response to a tiny detuning impulse: delay, discretisation and
the interpolation between detuning samples included), from the steady state at the first sample as the exact loop
starts; the drive that holds the amplitude is then |u|^2 = 1 + (w - phi)^2. Wherever that demand comes within GUARD
of the amplifier's limit it runs the exact kernel instead, from the linear state a little before, until the exact
phase and amplitude errors are back on the linear ones (within SETTLE_TOL of the lock-loss limits over a settling
stretch).
Both return a :class:`LoopTrace`; tests/test_rfloop.py checks the fast one against the exact one, saturated and not.
"""

import dataclasses
import functools
import math
from dataclasses import dataclass

import numpy as np
from scipy import stats

from benchfit.errors import InputError
from benchfit.rfloop import cavity as cav
from benchfit.rfloop import kernel
from benchfit.rfloop.settings import Loop

#: the fast path runs the exact loop wherever the linear demand |u|^2 exceeds (1 - GUARD) u_max^2 (the linear
#: demand is within ~1e-3 of the exact one where nothing saturates: tests/test_rfloop.py)
GUARD = 0.005
#: the exact stretch ends once its phase error has stayed within this share of the lock-loss phase limit of the
#: linear one for a settling stretch
SETTLE_TOL = 0.01
#: a stretch tested on its own starts after a gap of at least this many settling chunks without demand near the limit
MERGE_CHUNKS = 3
#: the phase limit the settling tolerance refers to when none is given (rad)
DEFAULT_PHASE_LIMIT = math.radians(1.0)
#: the amplitude limit likewise (relative)
DEFAULT_AMP_LIMIT = 0.01
#: the detuning impulse (rad/s) whose exact response gives the linear one
IMPULSE = 1e-3


@dataclass
class LoopTrace:
    """The loop over one detuning record, per detuning sample interval (columns of :mod:`benchfit.rfloop.kernel`)."""

    out: np.ndarray  # (n, kernel.N_OUT)
    loop: Loop
    exact_fraction: float = 1.0  # the share of the record stepped exactly
    stopped: bool = False  # fast_response(stop_at_loss=...) returned at the first lock loss: the trace is partial

    @property
    def seconds(self):
        return self.out.shape[0] / self.loop.fs_det

    def forward_power_w(self):
        """The forward power at each detuning sample (W)."""
        return self.out[:, kernel.POWER] * self.loop.p1_w

    def summary(self, phase_deg, amplitude_rel, hold_s):
        """The figures an operator reads, and the lock-loss episodes by the hold rule. The forward power is taken at
        the detuning's sample instants: between them the detuning is an interpolation, whose kinks the fast loop
        follows with transients of ~1 % of the power that a smooth detuning would not make."""
        o = self.out
        p1 = self.loop.p1_w
        episodes = lock_loss_episodes(o[:, kernel.PHASE_MAX], o[:, kernel.AMPLITUDE_MAX], self.loop.fs_det,
                                      math.radians(phase_deg), amplitude_rel, hold_s)
        return {"amplitude_error_rms": float(np.sqrt(np.mean(o[:, kernel.AMPLITUDE] ** 2))),
                "phase_error_rms_deg": float(np.degrees(np.sqrt(np.mean(o[:, kernel.PHASE] ** 2)))),
                "forward_power_mean_w": float(np.mean(o[:, kernel.POWER]) * p1),
                "forward_power_p999_w": float(np.percentile(o[:, kernel.POWER], 99.9) * p1),
                "forward_power_max_w": float(np.max(o[:, kernel.POWER]) * p1),
                "saturation_fraction": float(o[:, kernel.SATURATED].sum() / (o.shape[0] * self.loop.m)),
                "lock_losses": len(episodes), "episodes": episodes, "seconds": self.seconds}


def lock_loss_episodes(phase_max, amp_max, fs, phase_lim_rad, amp_lim, hold_s):
    """Lock is lost when the phase or the amplitude error stays beyond its limit for longer than ``hold_s``: the
    (start, end) sample indices of each such episode (one per stretch out of limits, however long). The errors
    are the largest within each sample interval, so an episode's length is resolved to one interval."""
    starts, ends = _runs((np.asarray(phase_max) > phase_lim_rad) | (np.asarray(amp_max) > amp_lim))
    need = hold_s * fs
    return [(int(a), int(b)) for a, b in zip(starts, ends, strict=True) if (b - a) > need]


def _runs(mask):
    """The stretches where a boolean array is true: (start indices, end indices, exclusive)."""
    edges = np.diff(np.r_[0, np.asarray(mask).astype(np.int8), 0])
    return np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)


def rate_per_hour(count, hours, level=0.95):
    """A Poisson rate per hour with its exact (Garwood) interval: (rate, lo, hi)."""
    if hours <= 0:
        raise InputError(f"no simulated time to count lock losses in ({hours!r} h)")
    a = 1.0 - level
    lo = 0.0 if count == 0 else stats.chi2.ppf(a / 2, 2 * count) / 2.0
    hi = stats.chi2.ppf(1 - a / 2, 2 * count + 2) / 2.0
    return count / hours, float(lo / hours), float(hi / hours)


def _detuning(det_hz):
    det = np.asarray(det_hz, dtype=float)
    if det.ndim != 1 or det.size < 2 or not np.all(np.isfinite(det)):
        raise InputError("the detuning record must be a finite 1D array of at least 2 samples")
    return 2.0 * math.pi * det


def _run(det_w, loop: Loop, k0, k1, state, ring, step0, out):
    return kernel.run_loop(det_w, k0, k1, loop.m, loop.dt, loop.w_half, loop.kp, loop.ki, loop.delay_steps,
                           loop.u_max, loop.lfd, state, ring, step0, out)


def steady_state(loop: Loop, dw):
    """The loop's steady state (V, I) at a constant detuning dw (rad/s), the amplifier unlimited: with integral
    action V = 1 and I = -i dw / omega_half; without, V = (1 + K_p) / (1 + K_p - i dw / omega_half), I = 0."""
    lam = 1.0 - 1j * dw / loop.w_half
    if loop.ki > 0:
        return 1.0 + 0j, lam - 1.0
    return (1.0 + loop.kp) / (lam + loop.kp), 0j


def exact_response(det_hz, loop: Loop):
    """The loop over the whole record, stepped exactly, from its steady state at the first detuning sample."""
    det_w = _detuning(det_hz)
    out = np.zeros((det_w.size, kernel.N_OUT))
    v0, i0 = steady_state(loop, det_w[0])
    state = np.array([v0, i0])
    ring = np.full(loop.delay_steps + 1, v0)
    _run(det_w, loop, 0, det_w.size, state, ring, 0, out)
    return LoopTrace(out, loop, 1.0)


@dataclass
class Linear:
    """The linearised loop's phase error and drive quadrature over a record (rad; units of the set point)."""

    phase: np.ndarray
    quad: np.ndarray

    @functools.cached_property
    def demand(self):
        """|u|^2 holding the field's amplitude: u = (V' + (omega_half - i delta_omega) V) / omega_half with
        V = exp(i phi) is exp(i phi) (1 + i (w - phi)) to the linear order of w, so |u|^2 = 1 + (w - phi)^2.
        (Computed once: the power searches read it at every stretch.)"""
        return 1.0 + (self.quad - self.phase) ** 2

    def near(self, u_max):
        """The samples where the demand comes within GUARD of the limit u_max^2 (kept for the last limit asked:
        the power search checks many stretches at one power before it tries the next)."""
        last = self.__dict__.get("_near")
        if last is None or last[0] != u_max:
            last = self.__dict__["_near"] = (u_max, np.flatnonzero(self.demand > (1.0 - GUARD) * u_max**2))
        return last[1]


def impulse_response(loop: Loop, n_max):
    """The phase error and drive quadrature at the detuning's sample instants k = 0, 1, ... after a unit detuning
    sample at k = 0 (rad and drive units per rad/s), from the exact kernel itself driven by a tiny impulse (its
    response is linear to ~1e-9 there): the loop's discrete dynamics, its delay and the interpolation between
    detuning samples all included, nothing truncated but the tail once it has decayed below 1e-12 of its peak."""
    tau = _slowest_time_constant(loop)
    k = int(min(n_max, math.ceil(40.0 * tau * loop.fs_det) + 4))
    det = np.zeros(k + 1)
    det[1] = IMPULSE
    out = np.zeros((k + 1, kernel.N_OUT))
    loop = dataclasses.replace(loop, u_max=math.inf)  # the linear loop: the amplifier never limits it
    _run(det, loop, 0, k + 1, np.array([1.0 + 0j, 0j]), np.full(loop.delay_steps + 1, 1.0 + 0j), 0, out)
    return out[1:, kernel.PHASE] / IMPULSE, out[1:, kernel.QUADRATURE] / IMPULSE


@functools.lru_cache(maxsize=256)
def _slowest_time_constant(loop: Loop):
    roots = cav.characteristic_roots(loop.w_half, loop.kp, loop.ki, loop.dt, loop.delay_steps)
    r = float(np.max(np.abs(roots)))
    if r >= 1.0:
        raise InputError(f"the loop is unstable at loaded Q {loop.loaded_q:g} (a closed-loop pole at |z| = {r:.6g})")
    return loop.dt / -math.log(r)


def linear_response(det_hz, loop: Loop, impulse=None):
    """phi and w of the linearised loop at the detuning's sample instants, the loop started at rest: the record
    convolved (FFT) with :func:`impulse_response` (``impulse``: it, when already computed for this loop)."""
    det_w = _detuning(det_hz)
    n = det_w.size
    h_phase, h_quad = impulse if impulse is not None else impulse_response(loop, n)
    nfft = 1 << int(math.ceil(math.log2(n + h_phase.size)))
    # from the steady state at the first sample, as the exact loop starts: the response to the change since then
    v0, i0 = steady_state(loop, det_w[0])
    spec = np.fft.rfft(det_w - det_w[0], nfft)
    phase = np.fft.irfft(spec * np.fft.rfft(h_phase, nfft), nfft)[:n] + math.atan2(v0.imag, v0.real)
    quad = np.fft.irfft(spec * np.fft.rfft(h_quad, nfft), nfft)[:n] + (1.0 + i0 + loop.kp * (1.0 - v0)).imag
    return Linear(phase, quad)


def fast_response(det_hz, loop: Loop, *, linear=None, phase_lim_rad=DEFAULT_PHASE_LIMIT, amp_lim=DEFAULT_AMP_LIMIT,
                  stop_at_loss=None):
    """The loop over the record: the linear response where the amplifier has headroom, the exact kernel around every
    stretch where the demand comes within GUARD of its limit (see the module docstring). ``linear``: the record's
    :func:`linear_response` at this loop, when already computed (it does not depend on the amplifier).
    ``stop_at_loss``: (phase_deg, amplitude_rel, hold_s): return as soon as an exact stretch loses lock by that rule
    (the trace is then incomplete, ``LoopTrace.stopped`` True: for a yes/no on lock)."""
    det_w = _detuning(det_hz)
    n = det_w.size
    lin = linear if linear is not None else linear_response(det_hz, loop)
    demand = lin.demand
    out = np.empty((n, kernel.N_OUT))
    out[:, kernel.PHASE] = lin.phase
    out[:, kernel.AMPLITUDE] = 0.0
    out[:, kernel.PHASE_MAX] = np.abs(lin.phase)
    out[:, kernel.AMPLITUDE_MAX] = 0.0
    out[:, kernel.POWER] = demand
    out[:, kernel.POWER_MAX] = np.maximum(demand, np.r_[demand[1:], demand[-1]])
    # the drive between samples follows the detuning interpolated linearly: the mean of a linear x^2 over the step
    x = lin.quad - lin.phase
    x1 = np.r_[x[1:], x[-1]]
    out[:, kernel.POWER_SUM] = (1.0 + (x * x + x * x1 + x1 * x1) / 3.0) * loop.m
    out[:, kernel.QUADRATURE] = lin.quad
    out[:, kernel.SATURATED] = 0.0
    near = np.flatnonzero(demand > (1.0 - GUARD) * loop.u_max**2)
    if near.size == 0:
        return LoopTrace(out, loop, 0.0)
    # the settling stretch: the slowest closed-loop time constant, a few times over (at least the cavity's)
    chunk, pre = _stretch_constants(loop)
    tol = (SETTLE_TOL * phase_lim_rad, SETTLE_TOL * amp_lim)
    if stop_at_loss is not None:
        # a yes/no on lock: the stretches of highest demand first, each from its own linear start
        split = np.diff(near) > MERGE_CHUNKS * chunk + pre
        starts = near[np.r_[True, split]]
        lasts = near[np.r_[split, True]]
        peaks = [float(demand[a:b + 1].max()) for a, b in zip(starts, lasts, strict=True)]
        exact = 0
        for k in np.argsort(peaks)[::-1]:
            a = max(0, int(starts[k]) - pre)
            b, lost = _settle(det_w, loop, lin, near, a, n, chunk, tol, out, rule=stop_at_loss,
                              min_end=int(lasts[k]) + 1)
            exact += b - a
            if lost:
                return LoopTrace(out, loop, min(1.0, exact / n), stopped=True)
        return LoopTrace(out, loop, min(1.0, exact / n))
    exact = 0
    pos = 0
    while True:
        later = near[near >= pos]
        if later.size == 0:
            break
        start = max(pos, int(later[0]) - pre)
        pos = _settle(det_w, loop, lin, near, start, n, chunk, tol, out)
        exact += pos - start
    return LoopTrace(out, loop, exact / n)


def _settle(det_w, loop, lin, near, start, n, chunk, tol, out, rule=None, min_end=0):
    """Step the loop exactly from the linear state at ``start``, a chunk at a time, into ``out``, until a chunk in
    which the amplifier never clipped, the phase error stayed within ``tol[0]`` of the linear one and the amplitude
    error within ``tol[1]`` (from there on the exact loop is the linear one until the demand nears the limit again);
    returns where it stopped. With ``rule`` (phase_deg, amplitude_rel, hold_s) it stops as well once the stretch
    has lost lock, and returns (end, lost). It does not stop before ``min_end``."""
    state, ring = _linear_state(lin, loop, start)
    step = start * loop.m
    cur = start
    lost = False
    run = 0  # consecutive intervals out of the lock limits at the end of the last chunk
    if rule is not None:
        ph_lim, am_lim, need = math.radians(rule[0]), rule[1], rule[2] * loop.fs_det
    while cur < n:
        end = min(n, cur + chunk)
        seg = out[cur:end]
        step = _run(det_w, loop, cur, end, state, ring, step, seg)
        if rule is not None:
            bad = (seg[:, kernel.PHASE_MAX] > ph_lim) | (seg[:, kernel.AMPLITUDE_MAX] > am_lim)
            lost, run = _extends_past(bad, run, need)
            if lost:
                cur = end
                break
        if end >= min_end and not seg[:, kernel.SATURATED].any() \
                and np.max(np.abs(seg[:, kernel.PHASE] - lin.phase[cur:end])) < tol[0] \
                and np.max(seg[:, kernel.AMPLITUDE_MAX]) < tol[1]:
            cur = end
            break
        cur = end
    return (cur, lost) if rule is not None else cur


def _extends_past(bad, run, need):
    """Whether a stretch out of limits, carried over (``run`` intervals) into ``bad``, lasts longer than ``need``
    intervals somewhere; and the run length at its end."""
    if not bad.any():
        return False, 0
    starts, ends = _runs(bad)
    lengths = ends - starts
    if starts[0] == 0:
        lengths[0] += run
    tail = int(lengths[-1]) if ends[-1] == bad.size else 0
    return bool(np.any(lengths > need)), tail


def _stretch_constants(loop):
    tau = max(1.0 / loop.w_half, _slowest_time_constant(loop))
    chunk = max(4, int(math.ceil(3.0 * tau * loop.fs_det)))
    pre = max(2, int(math.ceil(10.0 / (loop.w_half * (1.0 + loop.kp)) * loop.fs_det)))
    return chunk, pre


def stretches(lin: Linear, u_max):
    """The stretches where the linear demand comes within GUARD of the limit: [(start, end, peak index, peak)]."""
    demand = lin.demand
    mask = demand > (1.0 - GUARD) * u_max**2
    out = []
    for a, b in zip(*_runs(mask), strict=True):
        k = a + int(np.argmax(demand[a:b]))
        out.append((int(a), int(b), int(k), float(demand[k])))
    return out


def stretch_loses_lock(det_hz, loop: Loop, lin: Linear, index, rule, scratch, phase_lim_rad, det_w=None):
    """Whether the loop loses lock in the stretch of demand near the limit that holds sample ``index`` (stepped
    exactly from a little before it until it has settled, or lost lock by ``rule``), and the samples stepped.
    ``scratch``: a float array of at least (record length, kernel.N_OUT) to step into; ``det_w``: the record in
    rad/s, when already converted (the power search checks many stretches of one record)."""
    det_w = _detuning(det_hz) if det_w is None else det_w
    n = det_w.size
    near = lin.near(loop.u_max)
    if near.size == 0 or not np.any(near == index):
        return False, (index, index)
    # the stretch's start: the first sample of its run of near indices, with every earlier run whose aftermath may
    # not have settled by then (closer than MERGE_CHUNKS settling chunks): the exact loop starts on the linear state
    chunk, pre = _stretch_constants(loop)
    pos = int(np.searchsorted(near, index))
    gaps = np.flatnonzero(np.diff(near[: pos + 1]) > MERGE_CHUNKS * chunk + pre)
    first = int(near[gaps[-1] + 1]) if gaps.size else int(near[0])
    start = max(0, first - pre)
    # at least to the end of the last run of the index's cluster (the runs closer to each other than that): the
    # loop is stepped through the cluster's later runs as their own checks would step it (from the cluster's start),
    # so one check holds for all of them, not one per run from the start again
    after = near[pos:]
    breaks = np.flatnonzero(np.diff(after) > MERGE_CHUNKS * chunk + pre)
    last = int(after[breaks[0]]) if breaks.size else int(after[-1])
    end, lost = _settle(det_w, loop, lin, near, start, n, chunk, (SETTLE_TOL * phase_lim_rad, SETTLE_TOL * rule[1]),
                        scratch[:n], rule,
                        min_end=last + 1)
    return lost, (start, end)


def _linear_state(lin: Linear, loop: Loop, k):
    """The loop's state at detuning sample k from the linear response: V = exp(i phi), the integrator from
    u = exp(i phi) (1 + i (w - phi)) = 1 + K_p e + I with e = 1 - V(t - tau) ~ 1 - V, and the delayed fields all V."""
    v = complex(math.cos(lin.phase[k]), math.sin(lin.phase[k]))
    u = v * (1.0 + 1j * (lin.quad[k] - lin.phase[k]))
    integ = u - 1.0 - loop.kp * (1.0 - v)
    return np.array([v, integ]), np.full(loop.delay_steps + 1, v)
