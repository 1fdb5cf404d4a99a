"""The report's sections on operation: the microphonics records, the what-if's decision, its rows and margins, and
the RF loop under each candidate; and the text of a found scale and of the Monte Carlo's precision (which
``benchfit operate`` prints too)."""


from benchfit.report.page import _fmt, _pm


def _decision_section(op, fitjson):
    """What a lab manager reads first: the weight to machine, what it gives against today's damper, how sure."""
    rows = []
    for key, rec in op.decision_common.items():
        total = rec.get("total_forward_power_w")
        rows.append((f"one weight for every cavity, margin {key}", rec["summary"]
                     + (f"; {rec['n_cavities']} cavities, {total:.4g} W forward in all" if total else "")))
    for key, per in (op.decision_per_record or {}).items():
        for record, v in per["records"].items():
            rows.append((f"{record} its own weight, margin {key}", v["verdict"]))
        total = per["total_forward_power_w"]
        if total is not None:
            rows.append((f"each cavity its own weight, margin {key}", f"{total:.4g} W forward in all for the cavities "
                         "with a weight" + (f" ({', '.join(per['without_a_weight'])} without one)"
                                            if per["without_a_weight"] else "")))
    closure = op.closure
    sure = [realisations_text(op),
            f"closure on the installed damper holds for {sum(c['within'] for c in closure)} of {len(closure)} "
            + ("(record, dimension) checks" if len(op.dims or [1]) > 1 else "records"),
            "the bench fit is " + ("determined by its data" if fitjson["converged"] else "NOT determined by its data")]
    bad = [e["record"] for e in op.excitation if not e["reliable"]]
    if bad:
        sure.append("the excitation inference is unreliable for " + ", ".join(bad))
    rows.append(("how sure", "; ".join(sure)))
    rows.append(("model", op.assumptions))
    dims = " and ".join(f"{d}D" for d in op.dims or [1])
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
    for e in op.excitation:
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
                "holds" if c["within"] else "FAILS") for c in op.closure]
    drawn = bool(op.row_records)  # the figures exist (build_report draws them)
    out.append(("Operation: closure on the installed damper", "op_hist" if drawn and op.histograms else None,
                c_rows))
    margins = sorted({k for r in op.row_records for k in r if k.startswith("over_bandwidth_fraction_m")})
    p_rows = [("record", "weight (g)", "dim", "scale", "rms (Hz)", "99 % (Hz)", "peak (Hz)", "slipping",
               "uncontrolled") + tuple(f"beyond bandwidth, margin {m.split('_m')[1]}" for m in margins)
              + tuple(f"excursions per hour, margin {m.split('_m')[1]}" for m in margins)]
    for r in op.row_records:
        p_rows.append((r["record"], f"{r['weight_g']:g}", f"{r.get('dim', 1)}D", f"{r['scale']:g}",
                       f"{_fmt(r['rms_hz'], 3)} ({_fmt(r['rms_lo_hz'], 3)}..{_fmt(r['rms_hi_hz'], 3)})",
                       _interval(r, "p99_hz", "p99_lo_hz", "p99_hi_hz"), _fmt(r["peak_hz"], 3),
                       f"{100 * r['slip_fraction']:.2g} %",
                       f"{100 * r['uncontrolled_fraction']:.2g} %") + tuple(f"{100 * r[m]:.2g} %" for m in margins)
                      + tuple(_excursions(r, m.split("_m")[1]) for m in margins))
    out.append(("Operation: every weight under the excitation, scaled (estimates with their 95 % intervals; "
                f"{realisations_text(op)})" if op.row_records else "Operation: predictions",
                "op_scan" if drawn else None, p_rows))
    first = next((v for per in op.margins.values() for v in per.values()), {})
    ex_margins = list(first.get("excursion_limit_from_scale") or {})
    limit = op.max_excursions_per_hour
    m_rows = [("record", "weight (g)", "slips from scale", "loses control from scale")
              + tuple(f"more than {limit:g} excursions per hour from scale, margin {m}" if limit is not None
                      else f"breaks the excursion limit from scale, margin {m}" for m in ex_margins)]
    for name, per in op.margins.items():
        m_rows += [(name, w, scale_text(v, "slips_from_scale"), scale_text(v, "uncontrolled_from_scale"))
                   + tuple(scale_text(v, "excursion_limit_from_scale", m) for m in ex_margins)
                   for w, v in per.items()]
    m_rows.append(("assumptions", op.assumptions, "", "") + ("",) * len(ex_margins))
    out.append(("Operation: the margin each damper has", None, m_rows))
    for key, rec in (op.decision_common or {}).items():
        r_rows = [("weight (g)", "beyond bandwidth", "uncontrolled", "forward power (W)", "verdict")]
        r_rows += [(f"{v['weight_g']:g}", f"{100 * v['over_bandwidth_fraction']:.2g} %",
                    f"{100 * v['uncontrolled_fraction']:.2g} %", _fmt(v["forward_power_w"]), v["why"])
                   for v in rec["candidates"]]
        out.append((f"Operation: why each candidate won or lost (margin {key}, {rec['safety_factor']:g} times the "
                    "measured excitation)", None, r_rows))
    return out


def scale_text(v, name, margin=None):
    """A weight's scale for one criterion as the search found it (operation.scales): "2.31 (2.2 .. 2.43)", "2.31
    (2.2 .. 2.43), where the estimate changes from Rice to tail", "beyond the scan (> 5)", "below the scan
    (< 0.333)"; from the grid (no bracket): the scale, or "beyond the scan"."""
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
    switch = v.get(f"{name}_switch")
    if margin is not None and switch is not None:
        switch = switch.get(margin)
    if switch:
        # the crossing is where the rate's estimate changes (operation.scales.estimate_switch), not a rise of the rate
        text += f", where the estimate changes from {switch[0]} to {switch[1]}"
    return text + (", not resolved" if state == "not resolved" else "")


def realisations_text(op):
    """How many realisations the rows took, and whether they met the stated precision (``op``: an
    :class:`~benchfit.operation.result.OperationResult`)."""
    rows = op.row_records
    if not rows:
        return "no Monte Carlo rows"
    n = [r["n_realisations"] for r in rows]
    count = f"{min(n)}" if min(n) == max(n) else f"{min(n)} to {max(n)}"
    if op.fixed_realisations is not None or not op.precision:
        return f"{count} Monte Carlo realisations per weight and scale (a fixed count)"
    p = op.precision
    met = sum(bool(r.get("precision_met", True)) for r in rows)
    text = (f"{count} Monte Carlo realisations per weight and scale, as many as the precision needs (rms and 99 % "
            f"to +-{100 * p['rms_rel']:g} % and +-{100 * p['p99_rel']:g} %, slip fraction to +-{p['slip_abs']:g} or "
            f"+-{100 * p['slip_rel']:g} %, at {100 * p['level']:g} %)")
    if met < len(rows):
        text += (f"; {len(rows) - met} of {len(rows)} rows did NOT reach it within {op.max_realisations} "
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
