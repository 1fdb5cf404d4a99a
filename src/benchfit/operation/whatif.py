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

from benchfit.config.typed import section_or_defaults
from benchfit.errors import InputError
from benchfit.fits.damper import exact_shape_parameters
from benchfit.microphonics.analysis import check_mode_in_band, mode_tolerance, usable_band_hz
from benchfit.operation.decision import recommend, recommend_per_record
from benchfit.operation.estimate import Precision
from benchfit.operation.excitation import (
    assess_mode,
    cold_detuning_factor,
    cold_frequency_factor,
    failed_checks,
    fit_mode,
    force_psd,
)
from benchfit.operation.loop import LoopCase, loop_summary, run_loop_cases
from benchfit.operation.montecarlo import (
    FIRST_BATCH,
    ColdSystem,
    Prediction,
    excitation_margins,
    mode_frequency_hz,
    predict_weight,
)
from benchfit.operation.result import OperationResult
from benchfit.operation.scales import REALISATIONS as SEARCH_REALISATIONS
from benchfit.operation.scales import criteria, find_scales
from benchfit.pools import process_pool
from benchfit.projection.campaign import cavity, project_campaign
from benchfit.projection.weights import mu_n_per_kg

#: a record whose peak detuning reaches this share of the installed damper's cold plateau may have slipped
NEAR_SLIP = 0.5
#: bins of the detuning histograms under the measured excitation
HIST_BINS = 60


def cold_system(cfg, dfit, const, damper_off, rise):
    """The cavity at 4.2 K from a campaign's fit and constants."""
    if damper_off is None:
        raise InputError("the run has no damper-off results (f0): rerun the campaign")
    eps = cfg.constants.eps.value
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


@dataclasses.dataclass
class Plan:
    """What every record's what-if shares: the cold cavity, the weights, scales and margins, the projection's
    bandwidths, the precision and the decision's limits (:func:`plan_operation`)."""

    cfg: object
    const: object
    cold: ColdSystem
    rise: float
    tolerance: float
    installed: float
    safety: float
    max_rate: float
    precision: Precision
    realisations: int | None
    max_realisations: int
    first: int  # the realisations the RF loop can run on (the fixed count, or the first batch)
    find: bool
    scales: list
    weights: list
    margins: list
    dims: list
    seed: int
    projection_rows: list
    half: dict
    per_kg: float
    f_guess: float
    zeta_bench: float
    plateau_cold_installed: float
    loop: tuple | None

    @property
    def design_q(self):
        return {(r["weight_g"], r["margin"]): r["loaded_q"] for r in self.projection_rows}


def plan_operation(cfg, dfit, const, damper_off, weights_g, scales, *, realisations=None, precision=None,
                   max_realisations=None, seed=1, dims=(1,), loop=None):
    """The :class:`Plan` of a run's what-if (the arguments as :func:`operate` takes them)."""
    dims = sorted({int(d) for d in dims})
    if not dims or any(d not in (1, 2) for d in dims):
        raise InputError(f"dims must be 1 and/or 2, got {dims}")
    mic, op = section_or_defaults(cfg.settings, "microphonics"), section_or_defaults(cfg.settings, "operation")
    rise = mic.youngs_modulus_rise
    cold = cold_system(cfg, dfit, const, damper_off, rise)
    installed = mic.installed_weight_g or cfg.projection.reference_weight_g or max(dfit.weights_g)
    safety = float(mic.safety_factor)
    max_rate = float(op.max_excursions_per_hour)
    if precision is None:
        precision = Precision.from_settings(dataclasses.asdict(op.precision))
    if max_realisations is None:
        max_realisations = int(op.max_realisations)
    # the decision is taken at the safety factor, the closure on the installed damper at the measured excitation
    # (scale 1): both are always simulated (scales: [5] used to skip the closure without a word)
    scales = sorted({float(x) for x in scales} | {safety, 1.0})
    weights = sorted(set(float(w) for w in weights_g) | {float(installed)})
    margins = cfg.projection.margins
    rows_p = project_campaign(cfg, dfit, const, cavity(cfg), weights, margins, two_d=False)
    per_kg = mu_n_per_kg(dfit, const)
    f_guess = mode_frequency_hz(cold)
    if cold.kappa_contact is None:
        zeta_bench = (cold.xi1 + cold.xi2 * math.sqrt(cold.eps * cold.p)) / math.sqrt((1 + cold.eps) * (1 + cold.p))
    else:  # the elastic contact's stuck common mode (lower than Eq. 3's) and its damping
        from benchfit.model.elastic import stuck_common_mode_damping

        zeta_bench = stuck_common_mode_damping(cold.eps, cold.p, cold.xi1, cold.xi2, cold.kappa_contact)
    d_cold_installed = cold.s_hz_per_m * cold.phi_d * per_kg * installed * 1e-3 / cold.k1_cold_n_per_m
    return Plan(cfg=cfg, const=const, cold=cold, rise=rise, tolerance=mode_tolerance(cfg),
                installed=float(installed), safety=safety, max_rate=max_rate, precision=precision,
                realisations=realisations, max_realisations=max_realisations,
                first=realisations if realisations is not None else FIRST_BATCH,
                find=bool(op.find_scales), scales=scales,
                weights=weights, margins=list(margins), dims=dims, seed=seed, projection_rows=rows_p,
                half={(r["weight_g"], r["margin"]): r["loaded_bandwidth_hz"] / 2 for r in rows_p}, per_kg=per_kg,
                f_guess=f_guess, zeta_bench=zeta_bench,
                plateau_cold_installed=d_cold_installed * cold.plateau_amplitude, loop=loop)


def operate(cfg, dfit, const, damper_off, records, weights_g, scales, *, realisations=None, precision=None,
            max_realisations=None, seed=1, dims=(1,), progress=None, workers=None, loop=None):
    """Predictions for every (record, weight, scale, dim); ``records``: (name, detuning Hz, fs, analysis or None).
    ``realisations``: a fixed count per row; without it each row runs to ``precision`` (a
    :class:`~benchfit.operation.estimate.Precision`; the config's ``operation.precision`` without one), at most
    ``max_realisations`` (the config's without it).
    ``loop``: (RFCavity, LoopSettings, realisations) to run the RF loop on each weight's detuning at the safety factor
    (:mod:`benchfit.rfloop`): the result's ``loop`` is then :func:`loop_summary`'s.

    The same as :func:`gather` of one :func:`operate_records` per record (a workflow engine runs those as separate
    jobs: ``benchfit stage operation-record``).

    Returns an :class:`~benchfit.operation.result.OperationResult`.
    """
    plan = plan_operation(cfg, dfit, const, damper_off, weights_g, scales, realisations=realisations,
                          precision=precision, max_realisations=max_realisations, seed=seed, dims=dims, loop=loop)
    return gather(plan, [operate_records(plan, records, progress=progress, workers=workers)])


def _excitation(plan, name, det, fs, ra):
    """One record's excitation entry, and (s0, seconds, system, background, relative error of s0, histogram edges)
    when its spectrum shows the mode (else None)."""
    cold = plan.cold
    decimation = ra.decimation if ra is not None else 1
    check_mode_in_band(name, plan.f_guess, plan.tolerance, fs, decimation)
    try:
        mode = fit_mode(det, fs, plan.f_guess, usable_max_hz=usable_band_hz(fs, decimation))
    except InputError as exc:
        raise InputError(f"{name}: {exc}") from None
    lines = [pk["freq_hz"] for pk in (ra.peaks if ra is not None else []) if pk.get("kind") == "narrow line"]
    checks = assess_mode(mode, plan.f_guess, plan.tolerance, lines)
    refused = failed_checks(checks)
    fp = force_psd(mode, k1_n_per_m=plan.const.k1_n_per_m.value, p=cold.p, s_hz_per_m=cold.s_hz_per_m,
                   rise=plan.rise, kappa_contact=cold.kappa_contact)
    peak = float(np.max(np.abs(det - np.mean(det))))
    reasons = [f"the spectrum does not show the mode ({'; '.join(refused)}): no force is inferred from it"] \
        if refused else []
    if ra is not None and ra.non_gaussian:
        reasons.append("the histogram is not Gaussian (" + "; ".join(ra.gaussianity.get("reasons") or []) + ")")
    plateau = plan.plateau_cold_installed
    if peak > NEAR_SLIP * plateau:
        reasons.append(f"the peak detuning {peak:.3g} Hz reaches {100 * peak / plateau:.0f} % of "
                       f"the installed damper's cold plateau ({plateau:.3g} Hz): it may slip")
    entry = {"record": name, "mode": {k: getattr(mode, k) for k in (
        "f_mode_hz", "f_mode_stderr_hz", "zeta", "zeta_stderr", "level_hz2_per_hz", "level_stderr",
        "background_hz2_per_hz", "n_segments", "redchi", "success", "resolution_hz")},
        "mode_expected_hz": plan.f_guess, "mode_tolerance": plan.tolerance, "mode_checks": checks,
        "mode_accepted": not refused, "force": fp.to_dict(),
        "measured_rms_hz": float(np.std(det)), "peak_hz": peak, "reliable": not reasons,
        "unreliable_because": reasons}
    if refused:  # nothing is simulated from a record that does not show the mode
        return entry, None
    # the record's own damping: both viscous terms scaled so that the stuck mode has the fitted damping ratio
    # (the transfer the force was inferred through), the friction and the stiffnesses as on the bench
    k = mode.zeta / plan.zeta_bench
    entry["damping_scale_from_bench"] = k
    system = dataclasses.replace(cold, xi1=min(cold.xi1 * k, 0.5), xi2=min(cold.xi2 * k, 0.99))
    # the histograms under the measured excitation share the record's bins (1.5 times its largest detuning)
    edges = np.linspace(-1.5 * peak, 1.5 * peak, HIST_BINS + 1) if peak > 0 else None
    return entry, (fp.s0_n2_per_hz, det.size / fs, system, mode.background_hz2_per_hz,
                   fp.s0_stderr / fp.s0_n2_per_hz, edges)


def operate_records(plan, records, *, progress=None, workers=None):
    """The what-if of some of the run's records: their excitation, rows, closure, scales found, histograms and RF
    loop results, as plain data (:func:`gather` makes the decision from the parts of all records)."""
    excitation, rows, closure = [], [], []
    inferred = {}
    for name, det, fs, ra in records:
        entry, got = _excitation(plan, name, det, fs, ra)
        excitation.append(entry)
        if got is not None:
            inferred[name] = got
    loop, margins, safety = plan.loop, plan.margins, plan.safety
    used = [r for r in records if r[0] in inferred]
    tasks = [(rec, w, sc, dim) for rec in used for dim in plan.dims for w in plan.weights for sc in plan.scales]
    jobs = []
    for (name, _det, fs, _), w, sc, dim in tasks:
        s0, seconds, system, bg, _, edges = inferred[name]
        # the loop runs on the highest dimension computed: in 2D a stuck damper's detuning along the record's
        # direction is the 1D one (the directions decouple), and a slipping one's is the larger (the friction is
        # shared): 1D adds nothing to the loop's verdict but its cost
        keep = min(loop[2], plan.first) if loop is not None and sc == safety and dim == plan.dims[-1] else 0
        jobs.append(_Job(system, w, plan.per_kg * w * 1e-3, s0, fs, seconds, {m: plan.half[(w, m)] for m in margins},
                         sc, plan.realisations, plan.precision, plan.max_realisations, plan.seed, bg, dim,
                         edges if sc == 1.0 else None, keep, SEARCH_REALISATIONS if plan.find else 0))
    by_record = {(name, dim): [] for name, *_ in used for dim in plan.dims}
    histograms = []
    loop_cases = []
    design_q = plan.design_q
    # one bar over the rows and the scales' searches after them (each search one step)
    n_search = len(by_record) * len(plan.weights) if plan.find else 0
    rows_progress = (lambda k, n: progress(k, n + n_search)) if progress and n_search else progress
    cached = {"jobs": 0, "of": len(jobs), "search_evaluations": 0, "search_of": 0}
    for ((name, det, fs, _), w, sc, dim), (pr, hit) in zip(tasks, _run_jobs(jobs, workers, rows_progress),
                                                          strict=True):
        cached["jobs"] += hit
        rows.append({"record": name, **pr.to_row()})
        if pr.detunings:
            loop_cases.append(LoopCase(name, w, dim, fs, pr.detunings, all(pr.stuck),
                                       {m: design_q[(w, m)] for m in margins}))
        by_record[(name, dim)].append(pr)
        if pr.histogram is not None:
            histograms.append({"record": name, "weight_g": w, "dim": dim, **pr.histogram})
        if w == plan.installed and sc == 1.0:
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
    if plan.find:
        searches, keys = [], []
        template = {}  # (record, weight, dim) -> one of its jobs (the search replaces its scale)
        for j, ((rec, *_), jw, _sc, jd) in zip(jobs, tasks, strict=True):
            template.setdefault((rec, jw, jd), j)
        for (name, dim), preds in by_record.items():
            for w in plan.weights:
                job = template[(name, w, dim)]
                # the grid's points as the search's evaluations see them: the rows' first SEARCH_REALISATIONS
                # realisations alone (the same forces), so that every point of a search is the same figure of
                # the scale, and the rows' count (a fixed one, or the precision's) does not move the scales found
                grid = [(p.scale, dataclasses.replace(p.as_first(), histogram=None, detunings=None, stuck=None))
                        for p in preds if p.weight_g == w]
                searches.append(_Search(job._replace(realisations=SEARCH_REALISATIONS, edges=None, keep_detunings=0,
                                                     first_figures=0),
                                        grid, plan.max_rate, tuple(margins)))
                keys.append((name, f"{w:g}" if dim == 1 else f"{w:g} (2D)"))
        done = (lambda j: progress(len(jobs) + j, len(jobs) + n_search)) if progress else None
        for (name, key), found in zip(keys, _run_searches(searches, workers, done), strict=True):
            margins_by_record.setdefault(name, {})[key] = scales_of(found, margins)
            cached["search_evaluations"] += found["from_cache"]
            cached["search_of"] += found["evaluations"]
    else:
        for (name, dim), preds in by_record.items():
            for w, v in excitation_margins(preds).items():
                margins_by_record.setdefault(name, {})[f"{w:g}" if dim == 1 else f"{w:g} (2D)"] = v
    measured = {}
    for name, det, _fs, _ in records:
        edges = inferred[name][5] if name in inferred else None
        if edges is not None:
            c, _ = np.histogram(det - np.mean(det), edges)
            measured[name] = {"edges_hz": edges.tolist(), "density": (c / (det.size * np.diff(edges))).tolist()}
    results = run_loop_cases(loop_cases, loop[0], loop[1], workers) if loop is not None else []
    return {"records": [r[0] for r in records], "excitation": excitation, "rows": rows, "closure": closure,
            "margins": margins_by_record, "histograms": histograms, "measured_histograms": measured,
            "loop_results": [list(r) for r in results], "from_cache": cached}


def gather(plan, parts):
    """The what-if's document from the parts of :func:`operate_records` (in the records' order): the rows of all,
    the decision for every cavity and for each, and the RF loop's summary: an
    :class:`~benchfit.operation.result.OperationResult`."""
    doc = {k: [x for part in parts for x in part[k]] for k in ("excitation", "rows", "closure", "histograms")}
    doc["margins"] = {k: v for part in parts for k, v in part["margins"].items()}
    doc["measured_histograms"] = {k: v for part in parts for k, v in part["measured_histograms"].items()}
    rows, rows_p, safety, max_rate = doc["rows"], plan.projection_rows, plan.safety, plan.max_rate
    decision = recommend(rows, rows_p, plan.installed, safety,
                         left_out=[e["record"] for e in doc["excitation"] if not e["mode_accepted"]],
                         max_rate=max_rate)
    per_record = recommend_per_record(rows, rows_p, safety, max_rate=max_rate)
    cold, dims = plan.cold, plan.dims
    if cold.kappa_contact is None:
        what = " and ".join({1: "1D exact stick-slip", 2: "2D vector-Coulomb stick-slip"}[d] for d in dims)
    else:
        what = (" and ".join(f"{d}D" for d in dims) + " stick-slip with the fitted elastic (Jenkins) contact, "
                f"kappa_contact = {cold.kappa_contact:.3g}")
    loop = None
    if plan.loop is not None:
        results = [tuple(r) for part in parts for r in part["loop_results"]]
        verdicts = {(rec, float(m)): {c["weight_g"]: c["passes"] for c in v["candidates"]}
                    for m, per in per_record.items() for rec, v in per["records"].items()}
        loop = loop_summary(results, plan.loop[0], plan.loop[1], safety, plan.installed,
                            realisations=min(plan.loop[2], plan.first), verdicts=verdicts)
    return OperationResult(
        excitation=doc["excitation"], row_records=rows, closure=doc["closure"], margins=doc["margins"],
        histograms=doc["histograms"], measured_histograms=doc["measured_histograms"],
        installed_weight_g=plan.installed, dims=dims, decision_common=decision, decision_per_record=per_record,
        precision=dataclasses.asdict(plan.precision), fixed_realisations=plan.realisations,
        max_realisations=plan.max_realisations, max_excursions_per_hour=max_rate,
        contact="rigid" if cold.kappa_contact is None else "elastic", kappa_contact=cold.kappa_contact,
        assumptions=(f"{what} Monte Carlo; white tip force of the inferred density"
                     + ("; in 2D two independent components of that density (an isotropic excitation), the "
                        "detuning from the displacement along the record's direction" if 2 in dims else "")
                     + "; the cold cavity: detuning per force and plateau / (1 + rise), "
                     "frequencies x sqrt(1 + rise); the viscous damping scaled so that the stuck mode has the "
                     "record's damping ratio; the record's broadband background added unchanged; each weight's "
                     "loaded bandwidth from the projection (bench plateau); the common decision takes the "
                     "worst record and dimension, each cavity's its own worst dimension"),
        loop=loop)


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
    first_figures: int = 0  # with the scales searched: the figures of the first SEARCH_REALISATIONS alone too


def _job(j):
    """One job's prediction, and whether it came from the what-if's cache (an earlier run computed it:
    :mod:`~benchfit.operation.memo`)."""
    from benchfit.operation.memo import cached_doc

    return cached_doc("operation-mc", j._asdict(), lambda: _compute(j), Prediction.to_stored, Prediction.from_stored)


def _compute(j):
    return predict_weight(j.system, j.weight_g, j.mu_n, j.s0, j.fs, j.seconds, half_bandwidths_hz=j.half,
                          scale=j.scale, realisations=j.realisations, precision=j.precision,
                          max_realisations=j.max_realisations, seed=j.seed,
                          background_hz2_per_hz=j.background, dim=j.dim, hist_edges_hz=j.edges,
                          keep_detunings=j.keep_detunings, first_figures=j.first_figures)


class _Search(NamedTuple):
    """One (record, weight, dim)'s scale search: a fixed-count job (its scale replaced at each evaluation), the
    grid's predictions, and the decision's limit and margins."""

    job: _Job
    grid: list
    max_rate: float
    margins: tuple


def _search(t):
    """find_scales' result, with "from_cache": how many of its evaluations an earlier run had computed."""
    hits = []

    def evaluate(sc):
        pred, hit = _job(t.job._replace(scale=sc))
        hits.append(hit)
        return pred

    found = find_scales(evaluate, t.grid, criteria(t.max_rate, t.margins))
    return {**found, "from_cache": sum(hits)}


def _run_searches(searches, workers, done=None):
    """Every search, in worker processes when there are several CPUs; ``done(j)`` after the j-th."""
    if workers is None:
        from benchfit.cpus import available_cpus

        workers = available_cpus()
    out = []
    if workers <= 1 or len(searches) < 2:
        results = map(_search, searches)
        for found in results:
            out.append(found)
            if done:
                done(len(out))
        return out
    with process_pool(workers) as pool:
        for found in pool.map(_search, searches):
            out.append(found)
            if done:
                done(len(out))
    return out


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
    # where the rate's estimate changes across the bracket (operation.scales.estimate_switch): [below, above]
    out["excursion_limit_from_scale_switch"] = {k: v.get("estimate_switch") for k, v in ex.items()}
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
