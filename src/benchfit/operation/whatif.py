"""The operation what-if of a finished run: each online record's excitation, and every candidate under it (1D, 2D).

:func:`operate` reads the run's fit, constants and projection, infers each record's tip-force
spectral density (:mod:`benchfit.operation.excitation`), and runs the Monte Carlo of
:mod:`benchfit.operation.montecarlo` for every weight and excitation scale. The loaded
half-bandwidth a weight must stay within at a margin is the one the projection chose for it
(from the bench plateau, the conservative side of the cold one). The installed weight at scale 1
is the closure check: its predicted rms against the record's.

In 2D the excitation is taken isotropic: two independent tip-force components, each of the density inferred
from the record (which sees one direction); the detuning is the displacement along the record's direction.
The recommendation for one weight in every cavity takes the worst record and the worst dimension computed; the
per-cavity decision each record's own worst dimension.
"""

import dataclasses
import math
from typing import NamedTuple

import numpy as np

from benchfit.config.schema import default_of
from benchfit.errors import InputError
from benchfit.fits.damper import exact_shape_parameters
from benchfit.microphonics.analysis import check_mode_in_band, usable_band_hz
from benchfit.operation.estimate import Precision
from benchfit.operation.excitation import (
    assess_mode,
    cold_detuning_factor,
    cold_frequency_factor,
    failed_checks,
    fit_mode,
    force_psd,
)
from benchfit.operation.excursions import per_hour_text
from benchfit.operation.loop import LoopCase, loop_summary, run_loop_cases
from benchfit.operation.montecarlo import FIRST_BATCH, ColdSystem, excitation_margins, predict_weight
from benchfit.operation.scales import REALISATIONS as SEARCH_REALISATIONS
from benchfit.operation.scales import criteria, find_scales
from benchfit.pools import process_pool
from benchfit.projection.weights import mu_n_per_kg

#: a record whose peak detuning reaches this share of the installed damper's cold plateau may have slipped
NEAR_SLIP = 0.5
#: bins of the detuning histograms under the measured excitation
HIST_BINS = 60


def cold_system(cfg, dfit, const, damper_off, rise):
    """The cavity at 4.2 K from a campaign's fit and constants."""
    if damper_off is None:
        raise InputError("the run has no damper-off results (f0): rerun the campaign")
    eps = cfg.settings["constants"]["eps"]["value"]
    shape = exact_shape_parameters(dfit.free, eps)
    kappa = (dfit.free.extra.get("shape") or {}).get("kappa_contact")
    if kappa is not None:  # the elastic contact's own shape (p and xi2 follow from its common mode)
        sh = dfit.free.extra["shape"]
        shape = (sh["eps"], sh["p"], sh["xi1"], sh["xi2"])
    f0 = damper_off.resonance.value("f0_hz")
    return ColdSystem(*shape, f1_cold_hz=f0 * cold_frequency_factor(rise),
                      k1_cold_n_per_m=const.k1_n_per_m.value / cold_detuning_factor(rise),
                      s_hz_per_m=const.s_hz_per_m.value, phi_d=const.phi_d.value,
                      plateau_amplitude=dfit.free.value("a1"),
                      kappa_contact=None if kappa is None else float(kappa))


def operate(cfg, dfit, const, damper_off, records, weights_g, scales, *, realisations=None, precision=None,
            max_realisations=None, seed=1, dims=(1,), progress=None, workers=None, loop=None):
    """Predictions for every (record, weight, scale, dim); ``records``: (name, detuning Hz, fs, analysis or None).
    ``realisations``: a fixed count per row; without it each row runs to ``precision`` (a
    :class:`~benchfit.operation.estimate.Precision`; the config's ``operation.precision`` without one), at most
    ``max_realisations`` (the config's without it).
    ``loop``: (RFCavity, LoopSettings, realisations) to run the RF loop on each weight's detuning at the safety factor
    (:mod:`benchfit.rfloop`): the result then has ``"loop"`` (:func:`loop_summary`).

    Returns ``{"excitation": [...], "rows": [...], "closure": [...], "margins": {...}, "histograms": [...],
    "measured_histograms": {...}, "recommendation": {...}, "assumptions": ...}``.
    """
    dims = sorted({int(d) for d in dims})
    if not dims or any(d not in (1, 2) for d in dims):
        raise InputError(f"dims must be 1 and/or 2, got {dims}")
    from benchfit.stages import analysis
    from benchfit.stages import online as analysis_online

    s = cfg.settings
    mic = s.get("microphonics") or {}
    rise = mic.get("youngs_modulus_rise", default_of("microphonics", "youngs_modulus_rise"))
    tolerance = analysis_online.mode_tolerance(cfg)
    cold = cold_system(cfg, dfit, const, damper_off, rise)
    installed = mic.get("installed_weight_g") or s["projection"].get("reference_weight_g") or max(dfit.weights_g)
    safety = float(mic.get("safety_factor") or default_of("microphonics", "safety_factor"))
    op = s.get("operation") or {}
    max_rate = float(op.get("max_excursions_per_hour") or default_of("operation", "max_excursions_per_hour"))
    if precision is None:
        precision = Precision.from_settings(op.get("precision"))
    if max_realisations is None:
        max_realisations = int(op.get("max_realisations") or default_of("operation", "max_realisations"))
    first = realisations if realisations is not None else FIRST_BATCH
    find = bool(op.get("find_scales", default_of("operation", "find_scales")))
    # the decision is taken at the safety factor, the closure on the installed damper at the measured excitation
    # (scale 1): both are always simulated (scales: [5] used to skip the closure without a word)
    scales = sorted({float(x) for x in scales} | {safety, 1.0})
    weights = sorted(set(float(w) for w in weights_g) | {float(installed)})
    margins = s["projection"]["margins"]
    rows_p = analysis.project_stage(cfg, dfit, const, analysis.cavity(cfg), weights, margins, two_d=False)
    half = {(r["weight_g"], r["margin"]): r["loaded_bandwidth_hz"] / 2 for r in rows_p}
    per_kg = mu_n_per_kg(dfit, const)
    if cold.kappa_contact is None:
        f_guess = cold.f1_cold_hz * math.sqrt((1 + cold.p) / (1 + cold.eps))
        zeta_bench = (cold.xi1 + cold.xi2 * math.sqrt(cold.eps * cold.p)) / math.sqrt((1 + cold.eps) * (1 + cold.p))
    else:  # the elastic contact's stuck common mode (lower than Eq. 3's) and its damping
        from benchfit.model.elastic import stuck_common_mode, stuck_common_mode_damping

        f_guess = cold.f1_cold_hz * stuck_common_mode(cold.eps, cold.p, cold.kappa_contact)
        zeta_bench = stuck_common_mode_damping(cold.eps, cold.p, cold.xi1, cold.xi2, cold.kappa_contact)
    d_cold_installed = cold.s_hz_per_m * cold.phi_d * per_kg * installed * 1e-3 / cold.k1_cold_n_per_m
    plateau_cold_installed = d_cold_installed * cold.plateau_amplitude
    excitation, rows, closure = [], [], []
    edges = {}
    inferred = {}
    for name, det, fs, ra in records:
        decimation = ra.decimation if ra is not None else 1
        check_mode_in_band(name, f_guess, tolerance, fs, decimation)
        try:
            mode = fit_mode(det, fs, f_guess, usable_max_hz=usable_band_hz(fs, decimation))
        except InputError as exc:
            raise InputError(f"{name}: {exc}") from None
        lines = [pk["freq_hz"] for pk in (ra.peaks if ra is not None else []) if pk.get("kind") == "narrow line"]
        checks = assess_mode(mode, f_guess, tolerance, lines)
        refused = failed_checks(checks)
        fp = force_psd(mode, k1_n_per_m=const.k1_n_per_m.value, p=cold.p, s_hz_per_m=cold.s_hz_per_m, rise=rise,
                       kappa_contact=cold.kappa_contact)
        peak = float(np.max(np.abs(det - np.mean(det))))
        reasons = [f"the spectrum does not show the mode ({'; '.join(refused)}): no force is inferred from it"] \
            if refused else []
        if ra is not None and ra.non_gaussian:
            reasons.append("the histogram is not Gaussian (" + "; ".join(ra.gaussianity.get("reasons") or []) + ")")
        if peak > NEAR_SLIP * plateau_cold_installed:
            reasons.append(f"the peak detuning {peak:.3g} Hz reaches {100 * peak / plateau_cold_installed:.0f} % of "
                           f"the installed damper's cold plateau ({plateau_cold_installed:.3g} Hz): it may slip")
        excitation.append({"record": name, "mode": {k: getattr(mode, k) for k in (
            "f_mode_hz", "f_mode_stderr_hz", "zeta", "zeta_stderr", "level_hz2_per_hz", "level_stderr",
            "background_hz2_per_hz", "n_segments", "redchi", "success", "resolution_hz")},
            "mode_expected_hz": f_guess, "mode_tolerance": tolerance, "mode_checks": checks,
            "mode_accepted": not refused, "force": fp.to_dict(),
            "measured_rms_hz": float(np.std(det)), "peak_hz": peak, "reliable": not reasons,
            "unreliable_because": reasons})
        if refused:  # nothing is simulated from a record that does not show the mode
            edges[name] = None
            continue
        # the record's own damping: both viscous terms scaled so that the stuck mode has the fitted damping ratio
        # (the transfer the force was inferred through), the friction and the stiffnesses as on the bench
        k = mode.zeta / zeta_bench
        excitation[-1]["damping_scale_from_bench"] = k
        system = dataclasses.replace(cold, xi1=min(cold.xi1 * k, 0.5), xi2=min(cold.xi2 * k, 0.99))
        inferred[name] = (fp.s0_n2_per_hz, det.size / fs, system, mode.background_hz2_per_hz,
                          fp.s0_stderr / fp.s0_n2_per_hz)
        # the histograms under the measured excitation share the record's bins (1.5 times its largest detuning)
        edges[name] = np.linspace(-1.5 * peak, 1.5 * peak, HIST_BINS + 1) if peak > 0 else None
    used = [r for r in records if r[0] in inferred]
    tasks = [(rec, w, sc, dim) for rec in used for dim in dims for w in weights for sc in scales]
    jobs = []
    for (name, _det, fs, _), w, sc, dim in tasks:
        s0, seconds, system, bg, _ = inferred[name]
        # the loop runs on the highest dimension computed: in 2D a stuck damper's detuning along the record's
        # direction is the 1D one (the directions decouple), and a slipping one's is the larger (the friction is
        # shared): 1D adds nothing to the loop's verdict but its cost
        keep = min(loop[2], first) if loop is not None and sc == safety and dim == dims[-1] else 0
        jobs.append(_Job(system, w, per_kg * w * 1e-3, s0, fs, seconds, {m: half[(w, m)] for m in margins}, sc,
                         realisations, precision, max_realisations, seed, bg, dim,
                         edges[name] if sc == 1.0 else None, keep))
    by_record = {(name, dim): [] for name, *_ in used for dim in dims}
    histograms = []
    loop_cases = []
    design_q = {(r["weight_g"], r["margin"]): r["loaded_q"] for r in rows_p}
    for ((name, det, fs, _), w, sc, dim), pr in zip(tasks, _run_jobs(jobs, workers, progress), strict=True):
        rows.append({"record": name, **pr.to_row()})
        if pr.detunings:
            loop_cases.append(LoopCase(name, w, dim, fs, pr.detunings, all(pr.stuck),
                                       {m: design_q[(w, m)] for m in margins}))
        by_record[(name, dim)].append(pr)
        if pr.histogram is not None:
            histograms.append({"record": name, "weight_g": w, "dim": dim, **pr.histogram})
        if w == float(installed) and sc == 1.0:
            # the range one record's rms falls in (the realisations' 2.5-97.5 %), widened by the force inference's
            # own uncertainty (rms ~ sqrt(S0): a relative error e of S0 is e/2 on the rms, so +-e is about two
            # standard errors)
            rms = float(np.std(det))
            e = inferred[name][4]
            lo, hi = max(0.0, pr.rms_spread_lo_hz * (1 - e)), pr.rms_spread_hi_hz * (1 + e)  # not negative
            closure.append({"record": name, "weight_g": w, "dim": dim, "measured_rms_hz": rms,
                            "predicted_rms_hz": pr.rms_hz,
                            "predicted_lo_hz": lo, "predicted_hi_hz": hi, "within": bool(lo <= rms <= hi)})
    margins_by_record = {}
    if find:
        searches, keys = [], []
        for (name, dim), preds in by_record.items():
            for w in weights:
                job = next(j for j, ((rec, *_), jw, _sc, jd) in zip(jobs, tasks, strict=True)
                           if rec == name and jw == w and jd == dim)
                grid = [(p.scale, dataclasses.replace(p, histogram=None, detunings=None, stuck=None))
                        for p in preds if p.weight_g == w]
                searches.append(_Search(job._replace(realisations=SEARCH_REALISATIONS, edges=None, keep_detunings=0),
                                        grid, max_rate, tuple(margins)))
                keys.append((name, f"{w:g}" if dim == 1 else f"{w:g} (2D)"))
        for (name, key), found in zip(keys, _run_searches(searches, workers), strict=True):
            margins_by_record.setdefault(name, {})[key] = scales_of(found, margins)
    else:
        for (name, dim), preds in by_record.items():
            for w, v in excitation_margins(preds).items():
                margins_by_record.setdefault(name, {})[f"{w:g}" if dim == 1 else f"{w:g} (2D)"] = v
    measured = {}
    for name, det, _fs, _ in records:
        if edges[name] is not None:
            c, _ = np.histogram(det - np.mean(det), edges[name])
            measured[name] = {"edges_hz": edges[name].tolist(),
                              "density": (c / (det.size * np.diff(edges[name]))).tolist()}
    decision = recommend(rows, rows_p, float(installed), safety,
                         left_out=[e["record"] for e in excitation if not e["mode_accepted"]], max_rate=max_rate)
    per_record = recommend_per_record(rows, rows_p, safety, max_rate=max_rate)
    if cold.kappa_contact is None:
        what = " and ".join({1: "1D exact stick-slip", 2: "2D vector-Coulomb stick-slip"}[d] for d in dims)
    else:
        what = (" and ".join(f"{d}D" for d in dims) + " stick-slip with the fitted elastic (Jenkins) contact, "
                f"kappa_contact = {cold.kappa_contact:.3g}")
    extra = {}
    if loop is not None:
        results = run_loop_cases(loop_cases, loop[0], loop[1], workers)
        verdicts = {(rec, float(m)): {c["weight_g"]: c["passes"] for c in v["candidates"]}
                    for m, per in per_record.items() for rec, v in per["records"].items()}
        extra["loop"] = loop_summary(results, loop[0], loop[1], safety, float(installed),
                                     realisations=min(loop[2], first), verdicts=verdicts)
    return {**extra, "excitation": excitation, "rows": rows, "closure": closure, "margins": margins_by_record,
            "histograms": histograms, "measured_histograms": measured,
            "installed_weight_g": float(installed), "dims": dims, "recommendation": decision,
            "precision": dataclasses.asdict(precision), "fixed_realisations": realisations,
            "max_realisations": max_realisations, "max_excursions_per_hour": max_rate,
            "decision_common": decision, "decision_per_record": per_record,
            "contact": "rigid" if cold.kappa_contact is None else "elastic", "kappa_contact": cold.kappa_contact,
            "assumptions": (f"{what} Monte Carlo; white tip force of the inferred density"
                            + ("; in 2D two independent components of that density (an isotropic excitation), the "
                               "detuning from the displacement along the record's direction" if 2 in dims else "")
                            + "; the cold cavity: detuning per force and plateau / (1 + rise), "
                            "frequencies x sqrt(1 + rise); the viscous damping scaled so that the stuck mode has the "
                            "record's damping ratio; the record's broadband background added unchanged; each weight's "
                            "loaded bandwidth from the projection (bench plateau); the common decision takes the "
                            "worst record and dimension, each cavity's its own worst dimension")}


class _Job(NamedTuple):
    """One (record, weight, scale, dim) Monte Carlo: the arguments of :func:`predict_weight`."""

    system: ColdSystem
    weight_g: float
    mu_n: float
    s0: float
    fs: float
    seconds: float
    half: dict
    scale: float
    realisations: int | None
    precision: Precision
    max_realisations: int
    seed: int
    background: float
    dim: int
    edges: object
    keep_detunings: int = 0  # at the safety factor when the RF loop runs: the realisations it runs on


def _job(j):
    return predict_weight(j.system, j.weight_g, j.mu_n, j.s0, j.fs, j.seconds, half_bandwidths_hz=j.half,
                          scale=j.scale, realisations=j.realisations, precision=j.precision,
                          max_realisations=j.max_realisations, seed=j.seed,
                          background_hz2_per_hz=j.background, dim=j.dim, hist_edges_hz=j.edges,
                          keep_detunings=j.keep_detunings)


class _Search(NamedTuple):
    """One (record, weight, dim)'s scale search: a fixed-count job (its scale replaced at each evaluation), the
    grid's predictions, and the decision's limit and margins."""

    job: _Job
    grid: list
    max_rate: float
    margins: tuple


def _search(t):
    return find_scales(lambda sc: _job(t.job._replace(scale=sc)), t.grid, criteria(t.max_rate, t.margins))


def _run_searches(searches, workers):
    if workers is None:
        from benchfit.cpus import available_cpus

        workers = available_cpus()
    if workers <= 1 or len(searches) < 2:
        return [_search(t) for t in searches]
    with process_pool(workers) as pool:
        return list(pool.map(_search, searches))


def scales_of(found, margins):
    """The operation.json entry of one weight's search: each criterion's scale, bracket and state."""
    out = {"evaluations": found["evaluations"]}
    for name in ("slips_from_scale", "uncontrolled_from_scale"):
        out[name] = found[name]["scale"]
        out[f"{name}_bracket"] = found[name]["bracket"]
        out[f"{name}_state"] = found[name]["state"]
    ex = {f"{m:g}": found[f"excursion_limit_from_scale_m{m:g}"] for m in margins}
    out["excursion_limit_from_scale"] = {k: v["scale"] for k, v in ex.items()}
    out["excursion_limit_from_scale_bracket"] = {k: v["bracket"] for k, v in ex.items()}
    out["excursion_limit_from_scale_state"] = {k: v["state"] for k, v in ex.items()}
    return out


def _run_jobs(jobs, workers, progress):
    """Every (record, weight, scale) Monte Carlo, in worker processes when there are several CPUs (each job is
    seeded on its own, so the results do not depend on how they are spread)."""
    if workers is None:
        from benchfit.cpus import available_cpus

        workers = available_cpus()
    if workers <= 1 or len(jobs) < 4:
        out = []
        for k, j in enumerate(jobs):
            out.append(_job(j))
            if progress:
                progress(k + 1, len(jobs))
        return out
    from benchfit.simulate import compile_ahead

    # so that the workers load the kernels, not compile them each
    for family in {("forced" if j.dim == 1 else "forced2d") if j.system.kappa_contact is None else "elastic2d"
                   for j in jobs}:
        compile_ahead.ready(family)
    # the costliest first (2D, strong excitation: the damper slips most), one job at a time, so that the two ends
    # of the queue balance the workers
    order = sorted(range(len(jobs)), key=lambda k: (-jobs[k].dim, -jobs[k].scale))
    out = [None] * len(jobs)
    with process_pool(workers) as pool:
        for done, (k, pr) in enumerate(zip(order, pool.map(_job, [jobs[k] for k in order]), strict=True)):
            out[k] = pr
            if progress:
                progress(done + 1, len(jobs))
    return out


#: a weight's motion counts as controlled when it is beyond 1.25 times the plateau at most this share of the time;
#: and, where a row has no excursion rate (a run made before), the share of time beyond the half-bandwidth the
#: loop can ride out
LOCK_LOSS_MAX = 1e-3


def _rate_state(mine, m, max_rate):
    """("passes" | "undecided" | "fails", the worst row, its rate, lo, hi) of a weight's rows on the excursion rate
    at margin m: passes when every row's 95 % interval is below ``max_rate`` per hour, fails when one row's is
    above it, undecided otherwise (an interval straddles the limit: more realisations would decide)."""
    key = f"excursions_per_hour_m{m:g}"
    if not all(key in r for r in mine):
        return None
    lo_k, hi_k = f"excursions_per_hour_lo_m{m:g}", f"excursions_per_hour_hi_m{m:g}"
    worst = max(mine, key=lambda r: (r[lo_k], r[hi_k]))
    if worst[lo_k] > max_rate:
        state = "fails"
    elif max(r[hi_k] for r in mine) <= max_rate:
        state = "passes"
    else:
        state = "undecided"
        worst = max(mine, key=lambda r: r[hi_k])
    return state, worst, worst[key], worst[lo_k], worst[hi_k]


def _judge(at, power, m, safety, max_rate=None):
    """Every weight's verdict on the rows ``at`` the safety factor (worst over their records and dimensions) at
    margin ``m``, and the passing weight needing the least forward power (None when none passes).

    A weight keeps the loop locked when its excursions beyond the half-bandwidth per hour are below ``max_rate``
    with 95 % confidence in every row (:func:`_rate_state`; rows made before the rates existed: beyond the
    half-bandwidth at most LOCK_LOSS_MAX of the time) and its motion stays controlled; one whose interval
    straddles the limit is undecided within the precision and is not recommended."""
    key = f"over_bandwidth_fraction_m{m:g}"
    verdicts = []
    for w in sorted({r["weight_g"] for r in at}):
        mine = [r for r in at if r["weight_g"] == w]
        over = max(r[key] for r in mine)
        unc = max(r["uncontrolled_fraction"] for r in mine)
        rate = _rate_state(mine, m, max_rate) if max_rate is not None else None
        if rate is not None:
            state, worst = rate[0], rate[1]
        else:
            state = "passes" if over <= LOCK_LOSS_MAX else "fails"
            worst = max(mine, key=lambda r: (r[key], r["uncontrolled_fraction"]))
        controlled = unc <= LOCK_LOSS_MAX
        if not controlled:
            state = "fails"
            worst = max(mine, key=lambda r: r["uncontrolled_fraction"])
        v = {"weight_g": w, "passes": state == "passes", "state": state, "over_bandwidth_fraction": over,
             "uncontrolled_fraction": unc, "worst_record": worst["record"], "worst_dim": worst.get("dim", 1),
             "p99_hz": max(r["p99_hz"] for r in mine),
             "forward_power_w": power[(w, m)]["forward_power_w"],
             "loaded_bandwidth_hz": power[(w, m)]["loaded_bandwidth_hz"]}
        if rate is not None:
            v.update({"excursions_per_hour": rate[2], "excursions_per_hour_lo": rate[3],
                      "excursions_per_hour_hi": rate[4], "max_excursions_per_hour": max_rate})
        if not controlled:
            v["lacks"] = f"not controlled {100 * unc:.2g} % of the time"
        elif rate is not None and state != "passes":
            v["lacks"] = (f"{'loses lock' if state == 'fails' else 'undecided within the precision'}: "
                          f"{per_hour_text(rate[2])} excursions per hour beyond its half-bandwidth (95 %: "
                          f"{per_hour_text(rate[3])} .. {per_hour_text(rate[4])}; at most {max_rate:g})")
        elif state != "passes":
            v["lacks"] = (f"loses lock: beyond its half-bandwidth {100 * over:.2g} % of the time (at most "
                          f"{100 * LOCK_LOSS_MAX:g} %)")
        verdicts.append(v)
    passing = [v for v in verdicts if v["passes"]]
    best = min(passing, key=lambda v: (v["forward_power_w"], v["weight_g"])) if passing else None
    for v in verdicts:
        if v is best:
            v["why"] = "recommended: the least forward power of the weights that keep the loop locked"
        elif not v["passes"]:
            v["why"] = (f"{v['lacks']} in {v['worst_record']} ({v['worst_dim']}D) at {safety:g} times the measured "
                        "excitation")
        else:
            v["why"] = (f"keeps the loop locked but needs {v['forward_power_w']:.4g} W against "
                        f"{best['forward_power_w']:.4g} W")
    return verdicts, best


def recommend(rows, projection_rows, installed_g, safety, left_out=(), max_rate=None):
    """Per margin, the one weight to machine for every cavity: of those whose predicted detuning, under the
    excitation times the safety factor, stays within its loaded half-bandwidth (excursions beyond it below
    ``max_rate`` per hour with 95 % confidence in the worst record, :func:`_judge`) and whose motion stays
    controlled, the one needing the least forward power; and why each other lost, or that it is undecided.

    ``left_out``: records whose spectrum does not show the mode (no rows): the decision says so, and with no record
    left no weight is recommended."""
    by_margin = {}
    power = {(r["weight_g"], r["margin"]): r for r in projection_rows}
    at = [r for r in rows if r["scale"] == safety]
    n_records = len({r["record"] for r in at})
    for m in sorted({r["margin"] for r in projection_rows}):
        verdicts, best = _judge(at, power, m, safety, max_rate)
        today = next((v for v in verdicts if v["weight_g"] == installed_g), None)
        if verdicts:
            summary = _summary(best, today, m, safety, verdicts)
            if left_out:
                its = "its" if len(left_out) == 1 else "their"
                summary += (f" (from the other records: {', '.join(left_out)} left out, {its} spectrum does not show "
                            "the mode)")
        else:
            summary = (f"no weight recommended: no record shows the mode ({', '.join(left_out)}: see the excitation "
                       "checks)" if left_out else "no weight recommended: no prediction at the safety factor")
        by_margin[f"{m:g}"] = {"margin": m, "safety_factor": safety,
                               "recommended_g": best["weight_g"] if best else None, "candidates": verdicts,
                               "installed": today, "left_out": list(left_out), "summary": summary,
                               "n_cavities": n_records,
                               "total_forward_power_w": best["forward_power_w"] * n_records if best else None}
    return by_margin


def recommend_per_record(rows, projection_rows, safety, max_rate=None):
    """Per margin and record, the weight that cavity needs (the passing one of least forward power under its own
    excitation times the safety factor), or what it lacks; and the forward power of the string so equipped."""
    power = {(r["weight_g"], r["margin"]): r for r in projection_rows}
    at = [r for r in rows if r["scale"] == safety]
    out = {}
    for m in sorted({r["margin"] for r in projection_rows}):
        per = {}
        for record in sorted({r["record"] for r in at}):
            verdicts, best = _judge([r for r in at if r["record"] == record], power, m, safety, max_rate)
            cheaper = _undecided_below(verdicts, best)
            if best is not None:
                verdict = (f"the {best['weight_g']:g} g damper, {best['forward_power_w']:.4g} W forward (within its "
                           f"{best['loaded_bandwidth_hz']:.3g} Hz bandwidth at {safety:g} times the excitation)")
                if cheaper:
                    verdict += f"; {_undecided_text(cheaper)}"
            elif cheaper:
                verdict = f"undecided within the precision: {_undecided_text(cheaper)}"
            else:
                near = min(verdicts, key=lambda v: (v["over_bandwidth_fraction"], v["uncontrolled_fraction"]))
                verdict = (f"no candidate keeps it locked at {safety:g} times its excitation; the nearest, "
                           f"{near['weight_g']:g} g, {near['lacks']}: it needs a heavier damper or a wider bandwidth")
            per[record] = {"recommended_g": best["weight_g"] if best else None,
                           "forward_power_w": best["forward_power_w"] if best else None, "verdict": verdict,
                           "summary": f"{record}: {verdict}", "candidates": verdicts}
        decided = [v for v in per.values() if v["recommended_g"] is not None]
        out[f"{m:g}"] = {"margin": m, "safety_factor": safety, "records": per,
                         "total_forward_power_w": sum(v["forward_power_w"] for v in decided) if decided else None,
                         "without_a_weight": [k for k, v in per.items() if v["recommended_g"] is None]}
    return out


def _undecided_below(verdicts, best):
    """The undecided weights that would need less forward power than ``best`` (all undecided ones without one)."""
    return [v for v in verdicts if v.get("state") == "undecided"
            and (best is None or v["forward_power_w"] < best["forward_power_w"])]


def _undecided_text(undecided):
    v = min(undecided, key=lambda v: v["forward_power_w"])
    return (f"the {v['weight_g']:g} g damper ({v['forward_power_w']:.4g} W) might do: its excursions, "
            f"{per_hour_text(v['excursions_per_hour_lo'])} .. {per_hour_text(v['excursions_per_hour_hi'])} per hour in "
            f"{v['worst_record']} ({v['worst_dim']}D), straddle the limit of {v['max_excursions_per_hour']:g} "
            f"(more realisations would decide)")


def _summary(best, today, margin, safety, verdicts=()):
    cheaper = _undecided_below(verdicts, best)
    if best is None:
        if cheaper:
            return (f"undecided within the precision at {safety:g} times the measured excitation with margin "
                    f"{margin:g}: no candidate is sure to keep the loop locked; {_undecided_text(cheaper)}")
        return (f"no candidate keeps the loop locked at {safety:g} times the measured excitation with margin "
                f"{margin:g}: widen the bandwidth, or look for heavier dampers")
    text = (f"machine the {best['weight_g']:g} g damper: at {safety:g} times the excitation measured online its "
            f"detuning stays within the {best['loaded_bandwidth_hz']:.3g} Hz loaded bandwidth (margin {margin:g}"
            + (f"; fewer than {best['max_excursions_per_hour']:g} excursions beyond it per hour, 95 %"
               if "max_excursions_per_hour" in best else "")
            + f"; 99 % of the time within {best['p99_hz']:.3g} Hz), for {best['forward_power_w']:.4g} W forward")
    if today is not None and today is not best:
        text += (f", against {today['forward_power_w']:.4g} W with today's {today['weight_g']:g} g "
                 f"({today['loaded_bandwidth_hz']:.3g} Hz bandwidth)")
    if cheaper:
        text += f"; {_undecided_text(cheaper)}"
    return text

