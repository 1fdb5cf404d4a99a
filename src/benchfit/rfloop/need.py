"""What the loop needs under a set of detuning realisations: the figures at a loaded Q, the amplifier power that keeps
lock, and the loaded Q that needs the least.

A :class:`Realisations` holds detuning records (Hz, one sample rate) and caches, per loaded Q, each record's linear
loop response (it does not depend on the amplifier). :func:`figures` pools the operator's figures over the records at
one loaded Q and amplifier limit: the rms errors, the forward power's mean, 99.9 % and maximum, the time in
saturation, and the lock losses per hour with their exact 95 % interval. :func:`power_needed` bisects the amplifier
limit to the least that loses lock nowhere in the simulated time (a rate below the Monte Carlo's reach,
``reach_per_hour``: the upper 95 % bound of a Poisson rate with no event seen); :func:`best_loaded_q` takes it over
a log-spaced grid of ``loaded_q_range`` and refines the least at the vertex of a parabola through it.
"""

import math

import numpy as np

from benchfit.rfloop import kernel
from benchfit.rfloop.fastpath import (
    fast_response,
    impulse_response,
    linear_response,
    rate_per_hour,
    stretch_loses_lock,
    stretches,
)
from benchfit.rfloop.settings import LoopSettings, RFCavity, make_loop

#: the amplifier power needed is bisected to this relative width
POWER_RTOL = 0.005
#: a stretch whose linear demand stays this far (relative) below the limit cannot saturate: the linear demand is
#: within ~1e-3 of the exact one (tests/test_rfloop.py), and the lock with no saturation is checked at the start
SATURATION_MARGIN = 0.01


class Realisations:
    """Detuning records under one excitation (the Monte Carlo's realisations), and their loops at each loaded Q."""

    def __init__(self, detunings_hz, fs, rfc: RFCavity, settings: LoopSettings):
        self.dets = [np.asarray(d, dtype=float) for d in detunings_hz]
        if not self.dets:
            raise ValueError("no detuning record to run the loop on")
        self.fs = float(fs)
        self.rfc = rfc
        self.s = settings
        self._lin = {}

    @property
    def hours(self):
        return sum(d.size for d in self.dets) / self.fs / 3600.0

    def reach_per_hour(self):
        """The lowest lock-loss rate the simulated time can tell from zero (95 %, no event seen)."""
        return rate_per_hour(0, self.hours)[2]

    def linear(self, loaded_q):
        key = float(loaded_q)
        if key not in self._lin:
            loop = make_loop(self.rfc, self.s, key, self.fs)
            imp = impulse_response(loop, max(d.size for d in self.dets))
            self._lin[key] = (loop, [linear_response(d, loop, imp) for d in self.dets])
        return self._lin[key]

    def max_demand_w(self, loaded_q):
        """The largest forward power the records ask of an unlimited amplifier (the linear loop's demand)."""
        loop, lins = self.linear(loaded_q)
        return max(float(lin.demand.max()) for lin in lins) * loop.p1_w

    def traces(self, loaded_q, amplifier_max_w):
        """Each realisation's whole :class:`~benchfit.rfloop.fastpath.LoopTrace` at this loaded Q and amplifier."""
        _, lins = self.linear(loaded_q)
        loop = make_loop(self.rfc, self.s, loaded_q, self.fs, amplifier_max_w=amplifier_max_w)
        for det, lin in zip(self.dets, lins, strict=True):
            yield fast_response(det, loop, linear=lin, phase_lim_rad=math.radians(self.s.lock_phase_deg),
                                amp_lim=self.s.lock_amplitude_rel)

    def loses_lock(self, loaded_q, amplifier_max_w):
        """Whether any realisation loses lock: the one of highest demand first, each stopped at its first loss."""
        _, lins = self.linear(loaded_q)
        loop = make_loop(self.rfc, self.s, loaded_q, self.fs, amplifier_max_w=amplifier_max_w)
        rule = (self.s.lock_phase_deg, self.s.lock_amplitude_rel, self.s.hold_s)
        for k in sorted(range(len(lins)), key=lambda k: -float(lins[k].demand.max())):
            tr = fast_response(self.dets[k], loop, linear=lins[k], phase_lim_rad=math.radians(rule[0]), amp_lim=rule[1],
                               stop_at_loss=rule)
            if tr.stopped or tr.summary(*rule)["lock_losses"]:
                return True
        return False


def figures(real: Realisations, loaded_q, amplifier_max_w=None):
    """The operator's figures pooled over the realisations at one loaded Q (amplifier: the settings' limit)."""
    s = real.s
    pmax = s.amplifier_max_w if amplifier_max_w is None else amplifier_max_w
    amp2 = ph2 = 0.0
    powers, sat, steps, losses, n = [], 0.0, 0, 0, 0
    episode = None
    for k, tr in enumerate(real.traces(loaded_q, pmax)):
        o = tr.out
        amp2 += float(np.sum(o[:, kernel.AMPLITUDE] ** 2))
        ph2 += float(np.sum(o[:, kernel.PHASE] ** 2))
        powers.append(o[:, kernel.POWER] * tr.loop.p1_w)
        sat += float(o[:, kernel.SATURATED].sum())
        steps += o.shape[0] * tr.loop.m
        n += o.shape[0]
        summ = tr.summary(s.lock_phase_deg, s.lock_amplitude_rel, s.hold_s)
        losses += summ["lock_losses"]
        if episode is None and summ["episodes"]:
            episode = _episode(tr, k, summ["episodes"][0])
    p = np.concatenate(powers)
    rate, lo, hi = rate_per_hour(losses, real.hours)
    return {"loaded_q": float(loaded_q), "amplifier_max_w": float(pmax),
            "amplitude_error_rms": math.sqrt(amp2 / n), "phase_error_rms_deg": math.degrees(math.sqrt(ph2 / n)),
            "forward_power_mean_w": float(p.mean()), "forward_power_p999_w": float(np.percentile(p, 99.9)),
            "forward_power_max_w": float(p.max()), "saturation_fraction": sat / steps, "lock_losses": losses,
            "lock_losses_per_hour": rate, "lock_losses_per_hour_lo": lo, "lock_losses_per_hour_hi": hi,
            "simulated_hours": real.hours, "episode": episode,
            "power_histogram": _histogram(p)}


def _episode(tr, k, span, pad_s=0.1):
    """A lock-loss episode's traces (phase deg, amplitude error, forward power W) with ``pad_s`` either side."""
    a, b = span
    pad = int(pad_s * tr.loop.fs_det)
    lo, hi = max(0, a - pad), min(tr.out.shape[0], b + pad)
    o = tr.out[lo:hi]
    return {"realisation": k, "t0_s": lo / tr.loop.fs_det, "fs_hz": tr.loop.fs_det,
            "start_s": a / tr.loop.fs_det, "end_s": b / tr.loop.fs_det,
            "phase_deg": np.degrees(o[:, kernel.PHASE]).tolist(), "amplitude_error": o[:, kernel.AMPLITUDE].tolist(),
            "forward_power_w": (o[:, kernel.POWER] * tr.loop.p1_w).tolist()}


def _histogram(p, bins=50):
    hi = float(p.max())
    lo = float(p.min())
    edges = np.linspace(lo, hi if hi > lo else lo + 1.0, bins + 1)
    c, _ = np.histogram(p, edges)
    return {"edges_w": edges.tolist(), "density": (c / (p.size * np.diff(edges))).tolist()}


def floor_w(real: Realisations, loaded_q):
    """Below the power that holds (1 - the amplitude limit) of the field on tune, lock is surely lost."""
    return real.linear(loaded_q)[0].p1_w * (1.0 - real.s.lock_amplitude_rel) ** 2


def power_needed(real: Realisations, loaded_q, rtol=POWER_RTOL):
    """The least amplifier power (W) at which no realisation loses lock at this loaded Q, to ``rtol``; None when
    no power does (the loop's gain alone cannot hold the errors within the lock limits), with the reason.

    Lock is lost, if anywhere, in a stretch where the demand nears the amplifier's limit, and each stretch is
    stepped from the linear state before it: so the power is raised stretch by stretch, the stretch of highest
    demand first, each bisected on its own (a stretch that holds at the power so far is only checked). A stretch
    that holds at a power holds at any higher one (more drive is never worse). The result is the least power at
    which every stretch holds: the whole record then holds, as :func:`figures` confirms (a test)."""
    loop0, lins = real.linear(loaded_q)
    s = real.s
    rule = (s.lock_phase_deg, s.lock_amplitude_rel, s.hold_s)
    top = real.max_demand_w(loaded_q) * (1.0 + rtol)  # the amplifier never limits: no saturation
    if real.loses_lock(loaded_q, top):
        return None, "the loop loses lock with the amplifier never saturating: its gain cannot hold the phase"
    scratch = np.empty((max(d.size for d in real.dets), kernel.N_OUT))
    phase_lim = math.radians(s.lock_phase_deg)
    dets_w = [2.0 * math.pi * d for d in real.dets]  # in rad/s once, for every stretch checked

    held = [[] for _ in lins]  # per realisation, the stretches stepped that held at a power at most today's

    def loses(k, index, power):
        loop = make_loop(real.rfc, s, loaded_q, real.fs, amplifier_max_w=power)
        lost, span = stretch_loses_lock(real.dets[k], loop, lins[k], index, rule, scratch, phase_lim,
                                        det_w=dets_w[k])
        if not lost:
            held[k].append(span)
        return lost

    power = floor_w(real, loaded_q)
    tests = 0
    while True:
        u_max = math.sqrt(power / loop0.p1_w)
        runs = sorted(((peak, k, idx) for k, lin in enumerate(lins) for _a, _b, idx, peak in stretches(lin, u_max)),
                      reverse=True)
        raised = False
        for peak, k, idx in runs:
            if peak < (1.0 - SATURATION_MARGIN) * u_max**2:
                break  # this stretch and every later one never reaches the limit: nothing saturates there
            if any(a <= idx < b for a, b in held[k]):
                continue  # within a stretch that held at a lower power
            tests += 1
            if not loses(k, idx, power):
                continue
            lo, hi = power, max(power, peak * loop0.p1_w) * (1.0 + rtol)
            mark = len(held[k])
            while hi / lo > 1.0 + rtol:
                mid = math.sqrt(hi * lo)
                tests += 1
                if loses(k, idx, mid):
                    lo = mid
                else:
                    hi = mid
            # what held during the bisection held at powers up to hi, not all at or below the power so far: keep
            # only the spans stepped at the final power (hi was tested, or is above every tried)
            del held[k][mark:]
            power = hi
            raised = True
            break
        if not raised:
            return power, f"{tests} stretch tests"


def best_loaded_q(real: Realisations):
    """The loaded Q in the settings' range needing the least amplifier power to keep lock, and that power: the
    power needed at ``loaded_q_points`` log-spaced values (those whose floor, :func:`floor_w`, is above the least
    found are skipped: they cannot need less), then at the vertex of the parabola (in log Q_L) through
    the least and its neighbours (the curve is flat there: the vertex's power is within a fraction of a percent of
    the least). Returns (best Q or None, power or None, [(Q, power or None)] of every Q tried)."""
    lo, hi = real.s.loaded_q_range
    grid = np.geomspace(lo, hi, real.s.loaded_q_points) if hi > lo else np.array([lo])
    tried = {}
    # from the narrowest bandwidth down: a loaded Q whose on-tune power alone, at the field the amplitude limit
    # allows, exceeds the least need found so far cannot do better (lock is surely lost below that floor)
    for q in sorted(map(float, grid), reverse=True):
        found = [p for p in tried.values() if p is not None]
        if found and floor_w(real, q) >= min(found):
            continue
        tried[q] = power_needed(real, q)[0]

    def need(q):
        return math.inf if tried[q] is None else tried[q]

    qs = sorted(tried)
    k = int(np.argmin([need(q) for q in qs]))
    if not math.isfinite(need(qs[k])):
        return None, None, sorted(tried.items())
    if 0 < k < len(qs) - 1 and all(math.isfinite(need(q)) for q in qs[k - 1:k + 2]):
        x = np.log(qs[k - 1:k + 2])
        y = np.array([need(q) for q in qs[k - 1:k + 2]])
        c2, c1, _ = np.polyfit(x, y, 2)
        if c2 > 0:
            q = float(np.exp(-c1 / (2 * c2)))
            if qs[k - 1] < q < qs[k + 1] and q not in tried:
                tried[q] = power_needed(real, q)[0]
    best = min(tried, key=need)
    return best, tried[best], sorted(tried.items())


def design_rows(real: Realisations, design_qls):
    """At each design loaded Q (``design_qls``: {margin: Q_L}, the projection's bandwidth for the damper), the
    operator's figures with the settings' amplifier and the amplifier power needed to keep lock."""
    rows, hists, episode = [], {}, None
    for m, q in sorted(design_qls.items()):
        p, why = power_needed(real, q)
        row, hist, ep = _figures_row(real, q, f"margin {m:g}", float(m), p, why)
        rows.append(row)
        hists[row["role"]] = hist
        episode = episode or ep
    return rows, hists, episode


def _figures_row(real, q, role, margin, power, why):
    f = figures(real, q)
    hist = f.pop("power_histogram")
    ep = f.pop("episode")
    row = {"role": role, "margin": margin, **f, "power_needed_w": power,
           "power_needed_note": why if power is None else ""}
    return row, hist, (None if ep is None else {"role": role, "loaded_q": float(q), **ep})


def assess(real: Realisations, design_qls, search=None):
    """The loop under one excitation: :func:`design_rows`, and the least-power loaded Q of the settings' range with
    its figures. ``search``: :func:`best_loaded_q`'s result when already found (for identical detuning). Returns a
    dict (rows, best_loaded_q, amplifier_power_needed_w, the search, the first lock-loss episode seen, the
    forward-power histograms)."""
    best_q, best_p, tried = search if search is not None else best_loaded_q(real)
    rows, hists, episode = design_rows(real, design_qls)
    if best_q is not None:
        row, hist, ep = _figures_row(real, best_q, "least power", None, best_p, "")
        rows.append(row)
        hists[row["role"]] = hist
        episode = episode or ep
    return {"rows": rows, "best_loaded_q": best_q, "amplifier_power_needed_w": best_p,
            "search": [[q, p] for q, p in tried], "episode": episode, "power_histograms": hists,
            "simulated_hours": real.hours, "reach_per_hour": real.reach_per_hour()}
