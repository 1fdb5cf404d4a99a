"""The stages of a campaign, each filling its fields of a :class:`~benchfit.results.CampaignResult`.

analysis (calibrate, damper-off fits, global damper fit) -> project -> microphonics. The report is
a view (:mod:`benchfit.report`). Nothing here writes a file: :meth:`benchfit.Campaign.run` calls
these in memory, and the runner calls the same functions and then writes what they produced, so
the Python API and ``benchfit run`` cannot disagree.
"""

import logging
import time

from benchfit.projection.campaign import cavity, project_campaign
from benchfit.stages import analysis

_QUIET = logging.getLogger("benchfit.stages")
_QUIET.addHandler(logging.NullHandler())


def compute_analysis(result, log=None):
    """Calibrate, fit the damper-off data and the global damper model; fills ``calibration``,
    ``converted``, ``damper_off``, ``fit``, ``constants`` and ``fit_json``.

    Parameters
    ----------
    result : CampaignResult
        With ``config`` and ``tables`` (the checked data).
    log : logging.Logger, optional
        Receives one line per step.

    Raises
    ------
    InputError
        A table that cannot be converted or fitted (named with its file).
    """
    log = log or _QUIET
    cfg, tables = result.config, result.tables
    for name, t in tables.items():
        log.info(f"ingest: {name}: {len(t)} points from {t.path.name}"
                 + (f", {len(t.excluded)} excluded" if t.excluded else ""))
    cal, conv = analysis.calibrate(cfg, tables)
    log.info(f"calibrate: K = {cal.k_v_per_rad:.5g} V/rad ({cal.source}), Q_L "
             f"{'fitted' if cal.loaded_q_fitted else 'from config'}")
    off = analysis.fit_damper_off(cfg, conv, tables)
    data = analysis.damper_data(cfg, conv, off, cal)
    t0 = time.perf_counter()
    dfit = analysis.fit_global(cfg, data, workers=result.workers)
    verdict = ("converged and determined" if dfit.determined else
               "converged but NOT DETERMINED by the data" if dfit.free.success else "DID NOT CONVERGE")
    log.info(f"fit: {dfit.free.name}, {verdict} in {time.perf_counter() - t0:.2f} s")
    const = analysis.constants(cfg, cal)
    fitjson = analysis.results_json(cfg, dfit, const)
    for w in fitjson["warnings"]:
        log.info(f"fit warning: {w}")
    result.calibration, result.converted, result.damper_off = cal, conv, off
    result.fit, result.constants, result.fit_json = dfit, const, fitjson
    return result


def compute_projection(result, log=None):
    """Project every candidate weight and margin (``projection_rows``); needs the analysis."""
    log = log or _QUIET
    cfg = result.config
    result.projection_rows = project_campaign(cfg, result.fit, result.constants, cavity(cfg))
    log.info(f"project: {len(result.projection_rows)} rows "
             f"({len(cfg.settings['projection']['candidates_g'])} weights)")
    return result


def compute_microphonics(result, log=None):
    """Analyse the online records (``microphonics``); needs the analysis. No-op without records."""
    from benchfit.stages import online

    log = log or _QUIET
    if not result.config.settings.get("microphonics"):
        result.microphonics = None
        return result
    res = online.analyse_online(result.config, result.tables, result.fit, result.fit_json, result.constants,
                                result.damper_off, analysed=result.analysed_records, quiet=result.quiet)
    result.microphonics = online.to_json(res, with_arrays=True)
    s = res["summary"]
    log.info(f"microphonics: {s['n_records']} records, mean rms {s['mean_rms_hz']:.3g} Hz, "
             f"{'all stick' if s['all_stick'] else 'the damper slips in some records'}")
    return result


def loop_of(cfg, settings=None):
    """(RFCavity, LoopSettings, realisations) of the config's ``rf`` section (``settings``: an rf dict instead), or
    None when it has none."""
    rf_settings = settings if settings is not None else cfg.settings.get("rf")
    if not rf_settings:
        return None
    from benchfit.rfloop.settings import from_campaign

    return (*from_campaign(cfg.settings, rf_settings), int(rf_settings["realisations"]))


def operation_plan(result):
    """The what-if's :class:`~benchfit.operation.whatif.Plan` for a result with its fit (None without an operation
    section)."""
    from benchfit.operation.whatif import plan_operation

    cfg = result.config
    op = cfg.operation
    if op is None:
        return None
    weights = op.weights_g or cfg.projection.candidates_g
    return plan_operation(cfg, result.fit, result.constants, result.damper_off, weights, op.scales,
                          realisations=op.realisations, seed=op.seed, dims=op.dims,
                          max_realisations=op.max_realisations, loop=loop_of(cfg))


def operation_part(result, plan, names=None):
    """:func:`~benchfit.operation.whatif.operate_records` of the result's online records (all, or ``names``)."""
    from benchfit.operation.whatif import operate_records
    from benchfit.progress import progress_callback
    from benchfit.stages.online import analyses_of, record_series

    recs = record_series(result.config, result.tables, result.fit, result.damper_off, names,
                         analysed=analyses_of(result.microphonics))
    return operate_records(plan, recs, progress=progress_callback("operation", result.quiet), workers=result.workers)


def compute_operation(result, log=None, parts=None):
    """Each candidate under the excitation of every online record (``operation``); needs the microphonics.
    ``parts``: the per-record results a workflow engine computed (``operation_part`` each), gathered instead of
    computing them here."""
    from benchfit.operation.whatif import gather

    log = log or _QUIET
    plan = operation_plan(result)
    if plan is None:
        result.operation = None
        return result
    if parts is None:
        parts = [operation_part(result, plan)]
    op = gather(plan, parts)
    recs = op.excitation
    result.operation = op
    bad = [e["record"] for e in op.excitation if not e["reliable"]]
    for e in op.excitation:
        if not e.get("mode_accepted", True):
            log.info(f"operation: {e['record']}: {e['unreliable_because'][0]}")
    from benchfit.operation.regime import whatif_regimes

    slipping = [f"{k}: {v}" for k, v in sorted(whatif_regimes(op).items()) if v.startswith("slips")]
    log.info("operation: the installed damper under the measured excitation: "
             + ("; ".join(slipping) if slipping else "stuck in every record"))
    if op.loop:
        for line in op.loop["summary"]:
            log.info(f"operation (RF loop): {line}")
    got = [p.get("from_cache") for p in parts if p.get("from_cache")]
    if got and any(g["jobs"] or g["search_evaluations"] for g in got):
        n = {k: sum(g[k] for g in got) for k in got[0]}
        log.info(f"operation: from the cache of earlier runs (the same inputs and code): {n['jobs']} of {n['of']} "
                 f"Monte Carlo rows, {n['search_evaluations']} of {n['search_of']} scale-search evaluations")
    ok = [c["record"] for c in op.closure if c["within"]]
    log.info(f"operation: {len(op.row_records)} predictions ({len(recs)} records); closure on the installed damper "
             f"holds for {len(ok)} of {len(op.closure)}"
             + (f"; excitation inference unreliable for {', '.join(bad)}" if bad else ""))
    return result
