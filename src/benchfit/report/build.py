"""report.html (self-contained, figures embedded) and report.md, from the result objects.

Every number in the report comes from the stage results (fit.json, the fit objects, the
projection rows); nothing is refitted here. Text from the configuration is escaped.
"""

import base64
import html
import json
import math
import re
from pathlib import Path

import numpy as np

from benchfit import __version__
from benchfit.fits.damper import exact_shape_parameters
from benchfit.report import figures
from benchfit.report.render import FigureJob, render


def _fmt(x, digits=4):
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "n/a"
    return f"{x:.{digits}g}"


def _pm(p, digits=4):
    if p.get("fixed"):
        return f"{_fmt(p['value'], digits)} (fixed{': ' + p['note'] if p.get('note') else ''})"
    return f"{_fmt(p['value'], digits)} ± {_fmt(p.get('stderr'), 2)}"


def _simulated_master_curve(shape, workers):
    from benchfit.simulate import circular_peak, master_curve

    q = np.geomspace(2e-3, 2.0, 14)
    res = master_curve(shape["eps"], shape["p"], shape["xi1"], shape["xi2"], q, workers=workers)
    ok = [r for r in res if r.converged]
    q2 = np.geomspace(5e-3, 1.6, 8)
    two = [circular_peak(shape["eps"], shape["p"], shape["xi1"], shape["xi2"], x) for x in q2]
    return ({"q": [r.q for r in ok], "amplitude": [r.amplitude for r in ok], "omega": [r.omega for r in ok],
             "not_converged": [r.q for r in res if not r.converged]},
            {"q": [c.q for c, x in zip(two, q2, strict=True) if c], "amplitude": [c.amplitude for c in two if c]})


def build_report(d: Path, res, log):
    """Figures and the HTML/Markdown report of a computed :class:`~benchfit.results.CampaignResult` into ``d``."""
    from benchfit.stages import analysis

    cfg, cal, conv, off, dfit, fitjson, rows = (res.config, res.calibration, res.converted, res.damper_off, res.fit,
                                                res.fit_json, res.projection_rows)
    s = cfg.settings
    truth = json.loads(Path(s["truth"]).read_text()) if s.get("truth") else None
    formats = tuple((s.get("report") or {}).get("formats") or ("png",))
    jobs = []

    def job(key, name, draw, size=(7.0, 4.5), cost=1.0, returns_data=False, **margins):
        # fixed margins in inches (render.fixed_margins): a layout engine would draw every figure twice
        jobs.append(FigureJob(key, name, draw, size, None, formats, {"cost": cost}, margins, returns_data))

    rec = None
    if "calibration" in (res.tables or {}):
        rec = res.tables["calibration"].data
    job("calibration", "calibration", lambda fig: figures.calibration(fig.add_subplot(), cal, rec))

    def damper_off(fig):
        figures.resonance(fig.add_subplot(1, 2, 1), conv["resonance"], off.resonance)
        if off.ringdown is not None:
            figures.ringdown(fig.add_subplot(1, 2, 2), conv["ringdown"], off.ringdown)

    job("damper_off", "damper_off", damper_off, (9.0, 3.8), cost=1.5, top=0.2, wspace=0.28)

    exact_amp = None
    exact_curve = dfit.free.extra.get("exact_curve")
    if exact_curve:
        from scipy.interpolate import PchipInterpolator

        f = PchipInterpolator(np.log(exact_curve["q"]), np.log(exact_curve["amplitude"]), extrapolate=True)

        def exact_amp(q):
            return np.exp(f(np.log(q)))

    table_files = {spec.path.name: name for name, spec in cfg.tables.items()}
    job("response", "response_curves",
        lambda fig: figures.response_curves(fig.add_subplot(), conv, dfit, list(cfg.weights_g), fitjson, exact_amp,
                                            sweeps=cfg.sweeps, table_files=table_files), (7.5, 5.5), cost=2.0)
    if fitjson.get("frequency_sweeps"):
        job("frequency_sweeps", "frequency_sweeps",
            lambda fig: figures.frequency_sweeps(fig.add_subplot(), fitjson["frequency_sweeps"],
                                                 fitjson.get("outliers") or []), (7.5, 4.5))

    grid = np.linspace(20, 1.25 * max(max(cfg.weights_g), max(s["projection"]["candidates_g"])), 40)
    band = analysis.project_stage(cfg, dfit, res.constants, analysis.cavity(cfg), list(grid), [0.0], two_d=False)
    job("weights", "max_detuning_vs_weight",
        lambda fig: figures.max_detuning_vs_weight(fig.add_subplot(), fitjson, band, truth))

    shape_d = dict(zip(("eps", "p", "xi1", "xi2"), exact_shape_parameters(dfit.free, s["constants"]["eps"]["value"]),
                       strict=True))
    sim1 = sim2 = None
    if exact_curve:
        sim1 = exact_curve
    elif s["report"]["simulate_master_curve"]:
        sim1, sim2 = _simulated_master_curve(shape_d, res.workers)
        if sim1["not_converged"]:
            log.info(f"report: exact master curve did not converge at q = {sim1['not_converged']}")
    job("master", "master_curve", lambda fig: figures.master_curve(fig.add_subplot(), shape_d, sim1, sim2))
    if s["report"]["simulate_master_curve"]:
        def ellipse(fig):
            # simulated in the worker that draws it (a tenth of a second, and the 2D kernel's loading), while the
            # other figures render; the report's numbers come back with the figure
            from benchfit.simulate.twod import elliptical_path

            q_mid = band_q_mid(dfit)
            path = elliptical_path(shape_d["eps"], shape_d["p"], shape_d["xi1"], shape_d["xi2"], q_mid, 0.1 * q_mid)
            figures.elliptical_path(fig.add_subplot(), path)
            return path

        job("ellipse", "elliptical_path", ellipse, (5.5, 5.0), cost=3.0, returns_data=True)

    online = res.microphonics
    if online:
        from benchfit.report.survey import survey_jobs

        recs = online["records"][:4]
        f_cold = online["cold_frequency"]["f_common_cold_hz"]

        if any("gaussianity" in r for r in online["records"]):
            # survey pages: their grid has every record's histogram and spectrum, the panels of "online"
            jobs.extend(survey_jobs(online["records"], f_cold))
        else:  # a run made before the survey pages
            def microphonics(fig):
                for i, r in enumerate(recs):
                    figures.microphonics_histogram(fig.add_subplot(len(recs), 2, 2 * i + 1), r)
                    figures.microphonics_psd(fig.add_subplot(len(recs), 2, 2 * i + 2), r, f_cold)

            job("online", "microphonics", microphonics, (9.0, 3.2 * len(recs)), cost=0.5 + 0.4 * len(recs),
                wspace=0.25, hspace=0.55)
        if not res.operation:  # the operation what-if supersedes the single-mode force equivalent
            job("choice", "damper_choice",
                lambda fig: figures.damper_choice(fig.add_subplot(), online["damper_choice"]), right=0.8)
    op = res.operation
    if op and op.get("histograms") is not None and op["rows"]:
        names = [e["record"] for e in op["excitation"] if e.get("mode_accepted", True)][:4]

        def op_hist(fig):
            for i, name in enumerate(names):
                figures.operation_histogram(fig.add_subplot((len(names) + 1) // 2, 2, i + 1), op, name)

        def op_scan(fig):
            for i, name in enumerate(names):
                figures.operation_scan(fig.add_subplot(len(names), 2, 2 * i + 1),
                                       fig.add_subplot(len(names), 2, 2 * i + 2), op, name)

        job("op_hist", "operation_histograms", op_hist, (9.0, 3.4 * ((len(names) + 1) // 2)),
            cost=0.5 + 0.3 * len(names), wspace=0.25, hspace=0.45)
        job("op_scan", "operation_scan", op_scan, (9.0, 3.0 * len(names)), cost=0.5 + 0.3 * len(names),
            wspace=0.25, hspace=0.5)

    loop = (op or {}).get("loop")
    if loop and loop.get("power_histograms"):
        loop_names = sorted({h["record"] for h in loop["power_histograms"]})[:4]

        def loop_power(fig):
            for i, name in enumerate(loop_names):
                figures.loop_power_histogram(fig.add_subplot((len(loop_names) + 1) // 2, 2, i + 1), loop, name)

        job("loop_power", "loop_forward_power", loop_power, (9.0, 3.4 * ((len(loop_names) + 1) // 2)),
            cost=0.5 + 0.3 * len(loop_names), wspace=0.25, hspace=0.45)
    if loop and loop.get("episode"):
        job("loop_episode", "loop_lock_loss", lambda fig: figures.loop_episode(
            fig.add_subplot(2, 1, 1), fig.add_subplot(2, 1, 2), loop["episode"], loop["settings"]["amplifier_max_w"]),
            (9.0, 5.0), hspace=0.35)

    figs, computed = render(jobs, d, with_data=True)
    doc = _document(cfg, cal, off, dfit, fitjson, rows, truth, figs, sim1, online, computed.get("ellipse"),
                    res.operation)
    md = _markdown(doc, figs)
    (d / "report.md.part").write_text(md, encoding="utf-8")
    (d / "report.md.part").replace(d / "report.md")
    page = _html(doc, figs)
    (d / "report.html.part").write_text(page, encoding="utf-8")
    (d / "report.html.part").replace(d / "report.html")
    log.info(f"report: {len(figs)} figures, report.html and report.md")


def band_q_mid(dfit):
    """q at the geometric centre of the damping-effective range (q1, q3) of a fit."""
    from benchfit.fits.damper import model_a1
    from benchfit.model import FOUR_OVER_PI

    f = dfit.free
    a1 = float(model_a1(f.value("omega1"), f.value("c")))
    return math.sqrt(2 * (f.value("xi1") + f.value("c")) * f.value("omega1") * a1
                     * (FOUR_OVER_PI + 2 * f.value("xi1") * a1))


def _document(cfg, cal, off, dfit, fitjson, rows, truth, figs, sim1, online=None, ellipse=None, operation=None):
    """The report's content as plain data (sections of rows), rendered to Markdown and HTML."""
    s = cfg.settings
    sections = []
    if operation and operation.get("recommendation"):
        sections.append(_decision_section(operation, fitjson))
    if operation and operation.get("loop"):
        sections += _loop_sections(operation["loop"], figs)
    head = [("campaign", s["campaign"]["name"]), ("cavity", s["campaign"]["cavity_id"]),
            ("notes", s["campaign"]["notes"]), ("config", str(cfg.path)), ("benchfit", __version__),
            ("fit model", fitjson["model"]),
            ("fit converged", "yes, and determined by the data" if fitjson["converged"] else
             "NO: the data do not determine the fit (see 'Determination'); every number below is for "
             "diagnosis only")]
    sections.append(("Campaign", None, head))
    gate = fitjson.get("determination") or {}
    if gate:
        g_rows = [("check", "result", "detail")]
        g_rows += [(c["check"], "pass" if c["passed"] else "FAIL", c["detail"]) for c in gate["checks"]]
        sections.append(("Determination: does the fit mean something?", None, g_rows))
    outliers = fitjson.get("outliers") or []
    if outliers:
        o_rows = [("table", "line", "drive (V) or frequency (Hz)", "reading (V, peak)", "residual (sigma)")]
        o_rows += [(o["table"], str(o["line"]) if o["line"] is not None else "n/a",
                    _fmt(o["x"]) + (" Hz" if o.get("x_is") == "freq_hz" else " V"),
                    _fmt(o["reading_v"]), f"{o['residual_sigma']:+.1f}") for o in outliers]
        sections.append((f"Outliers beyond 4 sigma (kept in the fit, {fitjson.get('loss', 'linear')} loss)", None,
                         o_rows))
    cal_rows = [("detector slope K (V/rad)", _pm(cal.fit.params["k_v_per_rad"].to_dict())),
                ("detector offset (V)", _pm(cal.fit.params["offset_v"].to_dict())),
                ("bench Q_L", _pm(cal.fit.params["loaded_q"].to_dict(), 5)),
                ("source", cal.source)]
    sections.append(("Calibration (Eq. 24, inverted exactly)", "calibration", cal_rows))
    r = off.resonance
    o_rows = [("f0 (Hz)", _pm(r.params["f0_hz"].to_dict(), 6)), ("Q", _pm(r.params["q"].to_dict())),
              ("xi1 from the sweep", _pm(r.params["xi"].to_dict()))]
    if off.ringdown is not None:
        o_rows.append(("xi1 from the ringdown", _pm(off.ringdown.params["xi"].to_dict())))
        cmp = off.damping_comparison
        o_rows.append(("sweep vs ringdown", f"{cmp['difference_sigma']:.1f} standard errors apart"
                       + ("" if cmp["agree"] else " — DISAGREE")))
    lin = off.drive_linearity
    o_rows += [("xi1 used (prior of the global fit)", f"{off.xi1['value']:.5g} ± {off.xi1['stderr']:.2g} "
                f"({off.xi1['source']})"),
               ("damper-off slope (Hz/V)", _pm(lin.params["slope_hz_per_v"].to_dict())),
               ("linearity exponent (expected 1)", _pm(lin.params["exponent"].to_dict()))]
    if off.common_mode:
        cm = off.common_mode
        o_rows += [("common mode (Hz)", f"{cm['f_common_hz']:.5g} ± {cm['f_common_stderr_hz']:.2g}"),
                   ("Omega1 = f_common/f0", f"{cm['omega1']:.5g} ± {cm['omega1_stderr']:.2g}")]
    sections.append(("Damper off and common mode", "damper_off", o_rows))

    p_rows = [("xi1", _pm(fitjson["xi1"])), ("Omega1", _pm(fitjson["omega1"], 6)),
              ("c = xi2 sqrt(eps p)", _pm(fitjson["xi2_sqrt_eps_p"])), ("A1", _pm(fitjson["A1"])),
              ("gain g (Hz per drive volt)", _pm(fitjson["gain_hz_per_v"])),
              ("eps", _pm(fitjson["eps"])), ("p", _pm(fitjson["p"])), ("xi2", _pm(fitjson["xi2"])),
              ("reduced chi-square (data scaled by their own noise; see Determination)",
               _fmt(fitjson["statistics"]["redchi"])),
              ("points", str(fitjson["statistics"]["n_points"]))]
    sections.append(("Global fit: shared parameters", "response", p_rows))
    w_head = ("weight (g)", "mu N (N)", "mu", "plateau (Hz)", "slip onset (V)", "stability boundary (V)")
    w_rows = [tuple([f"{w['weight_g']:g}"] + [_pm(w[k], 3) for k in ("mu_n", "mu", "plateau_hz",
                                                                      "slip_onset_drive_v", "instability_drive_v")])
              for w in fitjson["weights"]]
    sections.append(("Global fit: per weight", None, [w_head] + w_rows))
    sections.append(_contact_section(fitjson, rows))
    repeats = fitjson.get("repeats") or []
    if repeats:
        r_rows = [("weight (g)", "repeat", "gain factor (first sweep = 1)", "agrees with the first sweep")]
        r_rows += [(f"{r['weight_g']:g}", r["table"], _pm({"value": r["gain"], "stderr": r["gain_stderr"]}),
                    {True: "yes: ", False: "NO: "}.get(r["agrees"], "not checked") + r["agreement"])
                   for r in repeats]
        sections.append((f"Repeated sweeps (gain prior +/- {100 * repeats[0]['prior_rel']:g} %, one friction per "
                         "weight)", None, r_rows))
    fsw = fitjson.get("frequency_sweeps") or []
    if fsw:
        f_rows = [("weight (g)", "table", "drive (V)", "direction", "points", "residual rms (%)")]
        for c in fsw:
            r = np.log(np.asarray(c["fitted_hz"]) / np.asarray(c["measured_hz"]))
            f_rows.append((f"{c['weight_g']:g}", c["table"], _fmt(c["drive_v"]), c["direction"], str(len(r)),
                           f"{100 * float(np.sqrt(np.mean(r**2))):.2g}"))
        sections.append(("Frequency sweeps at one drive (exact steady states along the sweep direction)",
                         "frequency_sweeps", f_rows))
    ident = fitjson["identifiability"]
    i_rows = [(k, v if isinstance(v, str) else (v.get("summary") if isinstance(v, dict) and "summary" in v
                                                 else json.dumps(v)))
              for k, v in ident.items() if k != "regimes"]
    i_rows += [(f"{r['weight_g']:g} g points", f"stick {r['stick']}, plateau {r['plateau']}, large motion "
                f"{r['large_motion']}") for r in ident["regimes"]]
    full = fitjson.get("full_shape")
    if full:
        i_rows.append(("shape against the exact model",
                       f"{', '.join(full['parameters']) or 'none (held)'} fitted with the friction scales through the "
                       f"response linear in the shape; at the fitted shape it differs from the simulator by "
                       f"{full['check_max_log_error']:.2g} in log A (tolerance {full['check_tol']:g}; "
                       f"{full['centres']} centre(s), {full['tables_solved']} response tables)"))
    cmpd = fitjson.get("comparison") or {}
    if cmpd:
        i_rows.append(("plateau against weight (Fig. 12)", f"{cmpd['verdict']} (AIC free {cmpd['aic_free']:.1f}, "
                       f"proportional {cmpd['aic_proportional']:.1f})"))
    sections.append(("What the data determine", None, i_rows))
    warn = list(fitjson["warnings"])
    for key in ("resonance", "ringdown", "drive_linearity", "common_mode_fit"):
        fr = getattr(off, key)
        if fr is not None:
            warn += [f"{fr.name}: {w}" for w in fr.warnings]
    if off.damping_comparison and not off.damping_comparison["agree"]:
        warn.append(off.damping_comparison["warning"])
    warn += [f"calibration: {w}" for w in cal.fit.warnings]
    sections.append(("Warnings", None, [(w,) for w in warn] or [("none",)]))
    proj_head = ("weight (g)", "margin", "max detuning (Hz)", "95 % interval", "reduction (%)", "slip onset (V)",
                 "stability boundary (V)", "loaded bandwidth (Hz)", "Q_L", "forward power (W)", "saving (%)")
    proj = [(f"{r['weight_g']:g}", f"{r['margin']:g}", _fmt(r["max_detuning_hz"]),
             f"{_fmt(r['max_detuning_hz_lo'])} .. {_fmt(r['max_detuning_hz_hi'])}", _fmt(r["reduction_pct"], 3),
             _fmt(r["slip_onset_drive_v"]), _fmt(r["instability_drive_v"]), _fmt(r["loaded_bandwidth_hz"]),
             _fmt(r["loaded_q"]), _fmt(r["forward_power_w"]), _fmt(r["power_saving_pct"], 3)) for r in rows]
    title = "Projection to candidate weights"
    if not fitjson["converged"]:
        title += " (NOT DETERMINED: for diagnosis only, not for a damper decision)"
    sections.append((title, "weights", [proj_head] + proj))
    proj2d = [("weight (g)", "stability boundary 1D (V)", "stability boundary 2D, circular (V)",
               "max detuning 1D (Hz)", "2D circular, analytic (Hz)", "2D circular, exact (Hz)",
               "ellipse extra, dq = 0.1 q (Hz, Eq. 23)")]
    proj2d += [(f"{r['weight_g']:g}", _fmt(r["instability_drive_v"]), _fmt(r["instability_drive_2d_v"]),
                _fmt(r["max_detuning_hz"]), _fmt(r.get("max_detuning_2d_analytic_hz")),
                _fmt(r.get("max_detuning_2d_exact_hz")), _fmt(r.get("ellipse_extra_detuning_hz")))
               for r in rows if r["margin"] == rows[0]["margin"]]
    sections.append(("Drives in two orthogonal directions (Eqs. 11-21)", None, proj2d))
    if ellipse is not None:
        du = ellipse.u_extent - ellipse.u_extent_analytic
        sections.append(("Elliptical drive: exact simulation against Eqs. 16, 22 and 23", "ellipse", [
            ("drives", f"q = {ellipse.q:.4g} on v, q - dq = {ellipse.q - ellipse.dq:.4g} on u"),
            ("u extent, exact / analytic", f"{ellipse.u_extent:.5g} / {ellipse.u_extent_analytic:.5g}"),
            ("v extent, exact / analytic", f"{ellipse.v_extent:.5g} / {ellipse.v_extent_analytic:.5g}"),
            ("dA of Eq. 23", f"{ellipse.da:.4g}"),
            ("exact minus analytic along u", f"{du:+.4g} ({du / ellipse.da:+.2f} dA)"),
        ]))
    if online:
        sections += _online_sections(online, figs, superseded=bool(operation), operation=operation)
    if operation:
        sections += _operation_sections(operation)
    if truth is not None:
        sections.append(("Fitted values next to the truth (synthetic campaign)", None, _truth_rows(fitjson, truth)))
    sections.append(("Analytic model against the exact simulation", "master", [
        ("exact points", str(len(sim1["q"])) if sim1 else "not simulated (report.simulate_master_curve: false)")]))
    return {"title": f"benchfit report: {s['campaign']['name']}", "sections": sections}


def _contact_section(fitjson, rows):
    """Which contact the fit assumes, why, and what the other contact would give."""
    c = fitjson.get("contact") or {"model": "rigid", "reason": "not compared"}
    k = fitjson.get("kappa_contact")
    detail = fitjson.get("contact_detail") or {}
    out = [("contact model", "metric", "value")]
    out.append(("chosen", c["model"], c["reason"]))
    if k:
        out.append(("elastic", "kappa_contact = kt / k1",
                    f"{_fmt(k['value'])} (95 % {_fmt(k['lo95'])} .. {_fmt(k['hi95'])})"))
    el = detail.get("kappa_contact_elastic")
    if el and not k:
        bound = el.get("lower_bound")
        out.append(("elastic", "kappa_contact", f"best {_fmt(el.get('value'))}" +
                    (f"; > {_fmt(bound)} at 95 % (not distinguishable from rigid)" if bound else "")))
    for m in fitjson.get("model_comparison") or []:
        out.append((m["contact"], f"{m['model']}: chi-square / AIC / BIC ({m['n_params']} parameters)",
                    f"{m['chi2']:.1f} / {m['aic']:.1f} / {m['bic']:.1f}"))
    lr = detail.get("likelihood_ratio")
    if lr:
        out.append(("elastic vs rigid", "likelihood ratio", f"delta chi-square {lr['delta_chi2']:.1f}, "
                    f"p = {lr['p_value']:.2g} (half a chi-square with one degree of freedom)"))
    if rows and rows[0].get("max_detuning_hz_elastic") is not None:
        for r in rows:
            if r["margin"] == rows[0]["margin"]:
                out.append((f"{r['weight_g']:g} g", "max detuning rigid / elastic (Hz)",
                            f"{_fmt(r['max_detuning_hz_rigid'])} / {_fmt(r['max_detuning_hz_elastic'])}"))
    return ("Contact model: rigid slider or elastic (Jenkins) contact", None, out)


def _decision_section(op, fitjson):
    """What a lab manager reads first: the weight to machine, what it gives against today's damper, how sure."""
    rows = []
    for key, rec in op["recommendation"].items():
        total = rec.get("total_forward_power_w")
        rows.append((f"one weight for every cavity, margin {key}", rec["summary"]
                     + (f"; {rec['n_cavities']} cavities, {total:.4g} W forward in all" if total else "")))
    for key, per in (op.get("decision_per_record") or {}).items():
        for record, v in per["records"].items():
            rows.append((f"{record} its own weight, margin {key}", v["verdict"]))
        total = per["total_forward_power_w"]
        if total is not None:
            rows.append((f"each cavity its own weight, margin {key}", f"{total:.4g} W forward in all for the cavities "
                         "with a weight" + (f" ({', '.join(per['without_a_weight'])} without one)"
                                            if per["without_a_weight"] else "")))
    closure = op["closure"]
    sure = [realisations_text(op),
            f"closure on the installed damper holds for {sum(c['within'] for c in closure)} of {len(closure)} "
            + ("(record, dimension) checks" if len(op.get("dims") or [1]) > 1 else "records"),
            "the bench fit is " + ("determined by its data" if fitjson["converged"] else "NOT determined by its data")]
    bad = [e["record"] for e in op["excitation"] if not e["reliable"]]
    if bad:
        sure.append("the excitation inference is unreliable for " + ", ".join(bad))
    rows.append(("how sure", "; ".join(sure)))
    rows.append(("model", op["assumptions"]))
    dims = " and ".join(f"{d}D" for d in op.get("dims") or [1])
    return (f"Decision: the damper to machine ({dims} operation what-if)", None, rows)


def _loop_sections(loop, figs):
    """The RF loop: the amplifier power each damper needs to keep lock, per cavity, first; then its figures."""
    if not loop["rows"]:
        return [("Amplifier power needed, per damper (the RF loop simulated)", None,
                 [("RF loop", "not run: no record's excitation was determined (see the operation's excitation "
                              "checks), so there is no detuning to run it on")])]
    weights = sorted({float(w) for per in loop["per_record"].values() for w in per})
    margins = sorted({m for per in loop["per_record"].values() for v in per.values()
                      for m in v["power_needed_by_margin"]}, key=float)
    installed = loop["installed_weight_g"]
    head = ("cavity", "margin") + tuple(f"{w:g} g{' (today)' if w == installed else ''}" for w in weights) \
        + ("decision",)
    rows = [head]
    for name, per in loop["per_record"].items():
        for m in margins:
            cells = []
            for w in weights:
                v = per.get(f"{w:g}")
                p = None if v is None else v["power_needed_by_margin"].get(m)
                cells.append("" if v is None else ("no power holds lock" if p is None else
                                                   f"{p:.4g} W" + ("" if v["stuck"] else " (slips)")))
            dec = loop["decision_per_record"][name][m]
            rows.append((name, m, *cells, dec["summary"].split(": ", 1)[-1]))
    s = loop["settings"]
    reach = loop.get("reach_per_hour")
    minutes = loop["rows"][0]["simulated_hours"] * 60 if loop["rows"] else 0.0
    rows.append(("how sure", "", *([""] * len(weights)),
                 f"the power at which no lock loss occurs in the simulated time ({minutes:.3g} min per case: a rate "
                 f"below {reach:.3g} per hour at 95 %), bisected to 0.5 %, each damper at its design loaded Q; "
                 "the decision takes the dampers the Monte Carlo passes in that cavity (detuning within their "
                 "bandwidth, motion controlled); (slips): the damper slipped in the loop's realisations"
                 if reach else ""))
    rows.append(("loop", "", *([""] * len(weights)),
                 f"PI on the complex field error, kp {s['kp']:g}, ki {s['ki']:g} 1/s, delay {s['loop_delay_s']:g} s at "
                 f"{s['loop_sample_rate_hz']:g} Hz; amplifier {s['amplifier_max_w']:g} W; lock lost beyond "
                 f"{s['lock_loss']['phase_deg']:g} deg or {100 * s['lock_loss']['amplitude_rel']:g} % for longer "
                 f"than {1e3 * s['lock_loss']['hold_s']:g} ms; each damper at its design loaded Q (the projection's "
                 f"bandwidth), {loop['safety_factor']:g} times the measured excitation"))
    out = [("Amplifier power needed, per damper (the RF loop simulated)", "loop_power" if "loop_power" in figs
            else None, rows)]
    b_rows = [("cavity", "weight (g)", "least-power Q_L", "amplifier power there (W)", "Q_L searched")]
    for name, per in loop["per_record"].items():
        for w, v in per.items():
            dims = max(v["by_dim"], key=lambda e: e["dim"])
            b_rows.append((name, w, _fmt(v["best_loaded_q"], 3) if v["best_loaded_q"] else "none holds lock",
                           _fmt(v["amplifier_power_needed_w"]) if v["amplifier_power_needed_w"] else "",
                           ", ".join(f"{q:.3g}" for q, _ in dims["search"])))
    out.append(("RF loop: the loaded Q that needs the least amplifier, per cavity and damper",
                "loop_episode" if "loop_episode" in figs else None, b_rows))
    return out


def _operation_sections(op):
    """The operation what-if: the excitation per record, the closure, every weight at each scale, the limits."""
    out = []
    e_rows = [("record", "mode (Hz)", "bench predicts (Hz)", "damping ratio", "tip force (N^2/Hz)",
               "measured rms (Hz)", "inference")]
    for e in op["excitation"]:
        m, f = e["mode"], e["force"]
        expected = (f"{e['mode_expected_hz']:.4g} +/- {100 * e['mode_tolerance']:g} %" if "mode_expected_hz" in e
                    else "")
        e_rows.append((e["record"], _pm({"value": m["f_mode_hz"], "stderr": m["f_mode_stderr_hz"]}, 5), expected,
                       _pm({"value": m["zeta"], "stderr": m["zeta_stderr"]}, 3),
                       _pm({"value": f["s0_n2_per_hz"], "stderr": f["s0_stderr"]}, 3), _fmt(e["measured_rms_hz"]),
                       "reliable" if e["reliable"] else "UNRELIABLE: " + "; ".join(e["unreliable_because"])))
    out.append(("Operation: the excitation each online record shows (damper stuck, Eq. 3 at 4.2 K)", None, e_rows))
    c_rows = [("record", "installed (g)", "dim", "measured rms (Hz)", "predicted rms (Hz)", "range", "closure")]
    c_rows += [(c["record"], f"{c['weight_g']:g}", f"{c.get('dim', 1)}D", _fmt(c["measured_rms_hz"]),
                _fmt(c["predicted_rms_hz"]),
                f"{_fmt(c['predicted_lo_hz'], 3)} .. {_fmt(c['predicted_hi_hz'], 3)}",
                "holds" if c["within"] else "FAILS") for c in op["closure"]]
    drawn = op.get("histograms") is not None and bool(op["rows"])  # the figures exist (build_report draws them)
    out.append(("Operation: closure on the installed damper", "op_hist" if drawn and op["histograms"] else None,
                c_rows))
    margins = sorted({k for r in op["rows"] for k in r if k.startswith("over_bandwidth_fraction_m")})
    p_rows = [("record", "weight (g)", "dim", "scale", "rms (Hz)", "99 % (Hz)", "peak (Hz)", "slipping",
               "uncontrolled") + tuple(f"beyond bandwidth, margin {m.split('_m')[1]}" for m in margins)
              + tuple(f"excursions per hour, margin {m.split('_m')[1]}" for m in margins)]
    for r in op["rows"]:
        p_rows.append((r["record"], f"{r['weight_g']:g}", f"{r.get('dim', 1)}D", f"{r['scale']:g}",
                       f"{_fmt(r['rms_hz'], 3)} ({_fmt(r['rms_lo_hz'], 3)}..{_fmt(r['rms_hi_hz'], 3)})",
                       _interval(r, "p99_hz", "p99_lo_hz", "p99_hi_hz"), _fmt(r["peak_hz"], 3),
                       f"{100 * r['slip_fraction']:.2g} %",
                       f"{100 * r['uncontrolled_fraction']:.2g} %") + tuple(f"{100 * r[m]:.2g} %" for m in margins)
                      + tuple(_excursions(r, m.split("_m")[1]) for m in margins))
    out.append(("Operation: every weight under the excitation, scaled (estimates with their 95 % intervals; "
                f"{realisations_text(op)})" if op["rows"] else "Operation: predictions",
                "op_scan" if drawn else None, p_rows))
    first = next((v for per in op["margins"].values() for v in per.values()), {})
    ex_margins = list(first.get("excursion_limit_from_scale") or {})
    limit = op.get("max_excursions_per_hour")
    m_rows = [("record", "weight (g)", "slips from scale", "loses control from scale")
              + tuple(f"more than {limit:g} excursions per hour from scale, margin {m}" if limit is not None
                      else f"breaks the excursion limit from scale, margin {m}" for m in ex_margins)]
    for name, per in op["margins"].items():
        m_rows += [(name, w, scale_text(v, "slips_from_scale"), scale_text(v, "uncontrolled_from_scale"))
                   + tuple(scale_text(v, "excursion_limit_from_scale", m) for m in ex_margins)
                   for w, v in per.items()]
    m_rows.append(("assumptions", op["assumptions"], "", "") + ("",) * len(ex_margins))
    out.append(("Operation: the margin each damper has", None, m_rows))
    for key, rec in (op.get("recommendation") or {}).items():
        r_rows = [("weight (g)", "beyond bandwidth", "uncontrolled", "forward power (W)", "verdict")]
        r_rows += [(f"{v['weight_g']:g}", f"{100 * v['over_bandwidth_fraction']:.2g} %",
                    f"{100 * v['uncontrolled_fraction']:.2g} %", _fmt(v["forward_power_w"]), v["why"])
                   for v in rec["candidates"]]
        out.append((f"Operation: why each candidate won or lost (margin {key}, {rec['safety_factor']:g} times the "
                    "measured excitation)", None, r_rows))
    return out


def scale_text(v, name, margin=None):
    """A weight's scale for one criterion as the search found it (operation.scales): "2.31 (2.2 .. 2.43)", "beyond
    the scan (> 5)", "below the scan (< 0.333)"; from the grid (no bracket): the scale, or "beyond the scan"."""
    value = v.get(name)
    bracket = v.get(f"{name}_bracket")
    state = v.get(f"{name}_state")
    if margin is not None:
        value, bracket, state = (None if x is None else x.get(margin) for x in (value, bracket, state))
    if bracket is None:
        return _fmt(value) if value else "beyond the scan"
    lo, hi = bracket
    if state == "beyond the scan":
        return f"beyond the scan (> {_fmt(lo, 3)})" if lo is not None else "beyond the scan"
    if state == "below the scan":
        return f"below the scan (< {_fmt(hi, 3)})"
    text = f"{_fmt(value, 3)} ({_fmt(lo, 3)} .. {_fmt(hi, 3)})"
    return text + (", not resolved" if state == "not resolved" else "")


def realisations_text(op):
    """How many realisations the rows took, and whether they met the stated precision."""
    rows = op["rows"]
    if not rows:
        return "no Monte Carlo rows"
    n = [r["n_realisations"] for r in rows]
    count = f"{min(n)}" if min(n) == max(n) else f"{min(n)} to {max(n)}"
    if op.get("fixed_realisations") is not None or not op.get("precision"):
        return f"{count} Monte Carlo realisations per weight and scale (a fixed count)"
    p = op["precision"]
    met = sum(bool(r.get("precision_met", True)) for r in rows)
    text = (f"{count} Monte Carlo realisations per weight and scale, as many as the precision needs (rms and 99 % "
            f"to +-{100 * p['rms_rel']:g} % and +-{100 * p['p99_rel']:g} %, slip fraction to +-{p['slip_abs']:g} or "
            f"+-{100 * p['slip_rel']:g} %, at {100 * p['level']:g} %)")
    if met < len(rows):
        text += (f"; {len(rows) - met} of {len(rows)} rows did NOT reach it within {op.get('max_realisations')} "
                 "realisations (precision_met false in operation.csv)")
    return text


def _interval(r, key, lo, hi):
    if lo not in r:
        return _fmt(r[key], 3)
    return f"{_fmt(r[key], 3)} ({_fmt(r[lo], 3)}..{_fmt(r[hi], 3)})"


def _excursions(row, margin):
    """"rate (lo..hi) how" of a what-if row's excursions per hour at a margin; a dash for rows made before."""
    rate = row.get(f"excursions_per_hour_m{margin}")
    if rate is None:
        return "-"
    from benchfit.operation.excursions import SMALLEST_SHOWN, per_hour_text

    how = str(row.get(f"excursion_method_m{margin}", "")).split(" ")[0]
    lo, hi = row[f"excursions_per_hour_lo_m{margin}"], row[f"excursions_per_hour_hi_m{margin}"]
    if hi < SMALLEST_SHOWN:
        return f"{per_hour_text(hi)} ({how})"
    return f"{per_hour_text(rate)} ({per_hour_text(lo) if lo >= SMALLEST_SHOWN else '0'}..{per_hour_text(hi)}, {how})"


def _online_sections(online, figs=None, superseded=False, operation=None):
    """The online records; the single-mode damper choice only where no operation what-if replaces it. Where the
    what-if ran, the regime is its simulation of the installed damper under the record's excitation (the bench
    curve's placement, from the peak detuning alone, beside it)."""
    from benchfit.operation.regime import whatif_regimes

    sim = whatif_regimes(operation)
    head = ("record", "duration (s)", "rms (Hz)", "Gaussian sigma (Hz)", "peak (Hz)", "99.9 % (Hz)",
            "small-angle error at peak (%)", "main peak (Hz)", "regime", "margin to slip onset")
    rows = [head]
    for r in online["records"]:
        pk = r["peaks"][0]["freq_hz"] if r["peaks"] else None
        rows.append((r["name"], _fmt(r["duration_s"]), _fmt(r["rms_hz"]), _fmt(r["sigma_hz"]), _fmt(r["peak_hz"]),
                     _fmt(r["p999_hz"]), _fmt(r["small_angle_error_at_peak_pct"], 3), _fmt(pk, 5),
                     (f"{sim[r['name']]}; bench curve: {r['placement']['regime']}" if r["name"] in sim
                      else r["placement"]["regime"]), _fmt(r["placement"]["margin_to_slip_onset"], 3)))
    s = online["summary"]
    c = online["cold_frequency"]
    ch = online["damper_choice"]
    slipping = [f"{k} ({v.split(' (')[0]})" for k, v in sorted(sim.items()) if v.startswith("slips")]
    regime = ([("installed damper under the measured excitation (what-if)",
                "slips in " + ", ".join(slipping) if slipping else "stuck in every record")] if sim else [])
    summary = [("records", str(s["n_records"])), *regime, ("mean rms detuning (Hz)", _fmt(s["mean_rms_hz"])),
               ("mean Gaussian sigma (Hz)", _fmt(s["mean_sigma_hz"])),
               ("installed damper (g)", f"{s['installed_weight_g']:g}"),
               ("its slip-onset detuning (Hz)", _fmt(s["slip_onset_detuning_hz"])),
               ("operating half bandwidth f_r/2Q_L (Hz)", _fmt(s["half_bandwidth_hz"])),
               ("conversion", "Eq. 24 inverted exactly at the operating Q_L; the small-angle line is shown "
                              "only for comparison"),
               ("cold common mode", f"{c['f_common_bench_hz']:.4g} Hz on the bench x {c['frequency_ratio']:.4f} = "
                                    f"{c['f_common_cold_hz']:.4g} Hz at 4.2 K"),
               ] + [(f"{r['name']}: nearest spectral peak", f"{_fmt(r['nearest_peak_hz'], 5)} Hz "
                     f"({_fmt(r['difference_hz'], 2)} Hz from the projection)") for r in c["records"]]
    cand = [("weight (g)", "stability boundary (mN)", f"required, {ch['safety_factor']:g} x excitation (mN)",
             "safe", "max detuning (Hz)", "forward power (W)")]
    cand += [(f"{r['weight_g']:g}", _fmt(1e3 * r["stability_boundary_force_n"]), _fmt(1e3 * r["required_force_n"]),
              "yes" if r["safe"] else "no", _fmt(r["max_detuning_hz"]), _fmt(r["forward_power_w"]))
             for r in ch["candidates"]]
    verdict = (f"lightest safe damper: {ch['lightest_safe_g']:g} g (minimum {ch['minimum_weight_g']:.3g} g), "
               f"forward power {_fmt(ch.get('forward_power_w'))} W" if ch["lightest_safe_g"] is not None
               else f"no candidate is safe: at least {ch['minimum_weight_g']:.3g} g needed")
    # with survey pages the records' panels are on the survey grid below, not in a figure of their own
    out = [("Online microphonics records", "online" if figs is None or "online" in figs else None, rows),
           ("Online summary", None, summary)]
    if superseded:
        summary.append(("damper choice", "from the operation what-if (the Decision above): each candidate simulated "
                                         "under the excitation the records show, which replaces the single-mode "
                                         "force equivalent of the stability boundary"))
    else:
        out.append(("Damper choice (stability against detuning)", "choice", cand + [(verdict, "", "", "", "", "")]))
    if figs is not None and any(k.startswith("cavity:") for k in figs):
        from benchfit.report.survey import survey_sections

        out += survey_sections(online["records"], figs)
    return out


def _truth_rows(fitjson, truth):
    d = truth["derived"]
    prm = truth["parameters"]
    rows = [("quantity", "fitted", "truth", "fitted/truth - 1")]

    def add(name, fitted, true):
        rows.append((name, _fmt(fitted, 5), _fmt(true, 5), f"{100 * (fitted / true - 1):+.1f} %"))

    add("xi1", fitjson["xi1"]["value"], prm["xi1"])
    add("Omega1", fitjson["omega1"]["value"], d["omega1"])
    add("gain g (Hz/V)", fitjson["gain_hz_per_v"]["value"], d["gain_hz_per_v"])
    add("c = xi2 sqrt(eps p)", fitjson["xi2_sqrt_eps_p"]["value"], d["xi2_sqrt_eps_p"])
    tw = {r["weight_g"]: r for r in truth["weights"]}
    for w in fitjson["weights"]:
        t = tw.get(w["weight_g"])
        if t:
            add(f"mu N at {w['weight_g']:g} g (N)", w["mu_n"]["value"], t["mu_n"])
            add(f"plateau at {w['weight_g']:g} g (Hz)", w["plateau_hz"]["value"], t["plateau_hz_exact"])
    return rows


def _markdown(doc, figs=None):
    out = [f"# {_md(doc['title'])}", ""]
    for title, fig, rows in doc["sections"]:
        out += [f"## {title}", ""]
        if rows and len(rows[0]) > 2 and title != "Warnings":
            out.append("| " + " | ".join(_md(c) for c in rows[0]) + " |")
            out.append("|" + "---|" * len(rows[0]))
            rows = rows[1:]
            out += ["| " + " | ".join(_md(c) for c in r) + " |" for r in rows]
        elif title == "Warnings":
            out += [f"- {_md(r[0])}" for r in rows]
        else:
            out += [f"- **{_md(k)}**: {_md(v)}" for k, v in rows]
        if fig:
            name = Path(figs[fig]).name if figs and fig in figs else f"{_figname(fig)}.png"
            out += ["", f"![{_md(title)}](figures/{name})"]
        out.append("")
    return "\n".join(out)


_MD_SPECIAL = re.compile(r"([\\`*_\[\]<>|#!{}])")


def _md(text):
    """Text for a Markdown cell: every character Markdown or inline HTML would act on is escaped (a
    campaign name or note cannot become a link, an image, markup or a table column)."""
    return _MD_SPECIAL.sub(r"\\\1", " ".join(str(text).split("\n"))).replace("&", "&amp;")


_FIGNAMES = {"calibration": "calibration", "damper_off": "damper_off", "response": "response_curves",
             "weights": "max_detuning_vs_weight", "master": "master_curve", "online": "microphonics",
             "choice": "damper_choice", "ellipse": "elliptical_path", "frequency_sweeps": "frequency_sweeps",
             "op_hist": "operation_histograms", "op_scan": "operation_scan", "loop_power": "loop_forward_power",
             "loop_episode": "loop_lock_loss"}


def _figname(key):
    return _FIGNAMES[key]


def _html(doc, figs):
    esc = html.escape
    parts = ["<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>",
             f"<title>{esc(doc['title'])}</title><style>body{{font-family:sans-serif;max-width:1100px;margin:2em auto;"
             "padding:0 1em}table{border-collapse:collapse;margin:0.5em 0}td,th{border:1px solid #ccc;padding:3px 8px;"
             "font-size:90%}th{background:#eee}img{max-width:100%}.warn{color:#a00}</style></head><body>",
             f"<h1>{esc(doc['title'])}</h1>"]
    for title, fig, rows in doc["sections"]:
        parts.append(f"<h2>{esc(title)}</h2>")
        if title == "Warnings":
            parts.append("<ul>" + "".join(f"<li class='warn'>{esc(str(r[0]))}</li>" for r in rows) + "</ul>")
        elif rows and len(rows[0]) > 2:
            parts.append("<table><tr>" + "".join(f"<th>{esc(str(c))}</th>" for c in rows[0]) + "</tr>")
            for r in rows[1:]:
                parts.append("<tr>" + "".join(f"<td>{esc(str(c))}</td>" for c in r) + "</tr>")
            parts.append("</table>")
        else:
            parts.append("<table>" + "".join(f"<tr><th>{esc(str(k))}</th><td>{esc(str(v))}</td></tr>"
                                             for k, v in rows) + "</table>")
        if fig:
            data = base64.b64encode(Path(figs[fig]).read_bytes()).decode()
            parts.append(f"<p><img alt='{esc(title)}' src='data:image/png;base64,{data}'></p>")
    parts.append("</body></html>")
    return "\n".join(parts)
