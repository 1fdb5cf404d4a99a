"""report.html (self-contained, figures embedded) and report.md, from the result objects.

Every number in the report comes from the stage results (fit.json, the fit objects, the
projection rows); nothing is refitted here. Text from the configuration is escaped.
"""

import json
import math
from pathlib import Path

import numpy as np

from benchfit import __version__
from benchfit.fits.damper import exact_shape_parameters
from benchfit.projection.campaign import cavity, project_campaign
from benchfit.report import figures
from benchfit.report.operation_text import _decision_section, _loop_sections, _online_sections, _operation_sections
from benchfit.report.page import _fmt, _html, _markdown, _pm
from benchfit.report.render import FigureJob, render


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
    band = project_campaign(cfg, dfit, res.constants, cavity(cfg), list(grid), [0.0], two_d=False)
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
    if op is not None and op.row_records:
        names = [e["record"] for e in op.excitation if e.get("mode_accepted", True)][:4]

        def op_hist(fig):
            for i, name in enumerate(names):
                figures.operation_histogram(fig.add_subplot((len(names) + 1) // 2, 2, i + 1), op, name)

        def op_scan(fig):
            for i, name in enumerate(names):
                figures.operation_scan(fig.add_subplot(len(names), 2, 2 * i + 1),
                                       fig.add_subplot(len(names), 2, 2 * i + 2), op.row_records, name)

        job("op_hist", "operation_histograms", op_hist, (9.0, 3.4 * ((len(names) + 1) // 2)),
            cost=0.5 + 0.3 * len(names), wspace=0.25, hspace=0.45)
        job("op_scan", "operation_scan", op_scan, (9.0, 3.0 * len(names)), cost=0.5 + 0.3 * len(names),
            wspace=0.25, hspace=0.5)

    loop = op.loop if op is not None else None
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
    if operation is not None and operation.decision_common:
        sections.append(_decision_section(operation, fitjson))
    if operation is not None and operation.loop:
        sections += _loop_sections(operation.loop, figs)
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
        sections += _online_sections(online, figs, superseded=operation is not None, operation=operation)
    if operation is not None:
        sections += _operation_sections(operation)
    if truth is not None:
        sections.append(("Fitted values next to the truth (synthetic campaign)", None, _truth_rows(fitjson, truth)))
    sections.append(("Analytic model against the exact simulation", "master", [
        ("exact points", str(len(sim1["q"])) if sim1 else "not simulated (report.simulate_master_curve: false)")]))
    return {"title": f"benchfit report: {s['campaign']['name']}", "sections": sections}


def kappa_text(k):
    """kappa_contact with its 95 % interval, or, where the profile has more than one basin within it, the range
    it is not determined in and the basins' intervals."""
    spans = k.get("intervals") or []
    rough = k.get("profile_roughness")
    tail = f"; the profile's roughness {rough:.1f} in chi-square" if rough is not None else ""
    if len(spans) > 1:
        parts = ", ".join(f"{_fmt(a)} .. {_fmt(b)}" for a, b in spans)
        return (f"not determined between {_fmt(k['lo95'])} and {_fmt(k['hi95'])} ({len(spans)} basins of the "
                f"profile within 95 %: {parts}; the fit uses the lowest, {_fmt(k['value'])}){tail}")
    return f"{_fmt(k['value'])} (95 % {_fmt(k['lo95'])} .. {_fmt(k['hi95'])}{tail})"


def _contact_section(fitjson, rows):
    """Which contact the fit assumes, why, and what the other contact would give."""
    c = fitjson.get("contact") or {"model": "rigid", "reason": "not compared"}
    k = fitjson.get("kappa_contact")
    detail = fitjson.get("contact_detail") or {}
    out = [("contact model", "metric", "value")]
    out.append(("chosen", c["model"], c["reason"]))
    if k:
        out.append(("elastic", "kappa_contact = kt / k1", kappa_text(k)))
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
