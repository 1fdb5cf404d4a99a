"""Report figures. Each function draws on the ``ax`` it is given and returns it; nothing here
touches global pyplot state or shows a window.
"""

import numpy as np

from benchfit import model
from benchfit.fits import oscillator_amplitude
from benchfit.fits.damper import damper_off_detuning, damper_on_detuning, model_a1


def calibration(ax, cal, record=None):
    if record is not None:
        ax.plot(record["offset_hz"], record["detector_v"] * 1e3, "o", ms=3, label="record")
        x = np.linspace(record["offset_hz"].min(), record["offset_hz"].max(), 200)
    else:
        x = np.linspace(-1, 1, 200) * cal.f_r_hz / (2 * cal.loaded_q)
    ax.plot(x, cal.inverse(x, kind="sample") * 1e3, "-", label="fit, Eq. 24")
    ax.set_xlabel("generator offset (Hz)")
    ax.set_ylabel("detector output (mV)")
    ax.set_title(f"Detector calibration: K = {cal.k_v_per_rad:.4g} V/rad")
    ax.legend()
    return ax


def resonance(ax, table, fit, label="damper off"):
    ax.plot(table["freq_hz"], table["detuning_hz"], "o", ms=3, label=f"{label} (measured)")
    f = np.linspace(table["freq_hz"].min(), table["freq_hz"].max(), 400)
    ax.plot(f, oscillator_amplitude(f, fit.value("a0"), fit.value("f0_hz"), fit.value("q")), "-",
            label=f"fit: f0 = {fit.value('f0_hz'):.3f} Hz, Q = {fit.value('q'):.0f}")
    ax.set_xlabel("drive frequency (Hz)")
    ax.set_ylabel("detuning (Hz)")
    ax.legend(fontsize=8)
    return ax


def ringdown(ax, table, fit):
    ax.semilogy(table["time_s"], table["detuning_hz"], "o", ms=3, label="envelope (measured)")
    t = np.asarray(table["time_s"]) - table["time_s"].iloc[0]
    e = fit.value("e0") * np.exp(-t / fit.value("tau_s")) + fit.value("floor")
    ax.semilogy(table["time_s"], e, "-", label=f"fit: tau = {fit.value('tau_s'):.3f} s, Q = {fit.value('q'):.0f}")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("detuning envelope (Hz)")
    ax.legend(fontsize=8)
    return ax


def response_curves(ax, conv, dfit, weights_g, fitjson, exact_amp=None, sweeps=(), table_files=None):
    """Measured vs fitted detuning against drive, damper off and every weight (Fig. 11 style).

    ``sweeps`` (the config's SweepSpec list) overlays a weight's repeats (open squares) and draws a
    fixed-frequency drive sweep (triangles) with its own exact fitted curve; ``table_files`` maps a
    table's file name to its key in ``conv`` (to place the outliers).
    """
    f = dfit.free
    g, xi1, c, om = f.value("g"), f.value("xi1"), f.value("c"), f.value("omega1")
    a1 = f.value("a1") if dfit.a1_free else None
    off = conv["drive_sweep"]
    v = np.geomspace(min(off["drive_v"].min(), 1e-3), max(off["drive_v"].max(), 1.5), 300)
    ax.loglog(off["drive_v"], off["detuning_hz"], "ks", ms=3, label="damper off")
    ax.loglog(v, damper_off_detuning(v, g, xi1), "k-", lw=0.8)
    colors = ["C0", "C1", "C2", "C3", "C4", "C5"]
    drive_sweeps = [sp for sp in sweeps if sp.kind != "frequency"]
    lr = (f.extra.get("log_residuals") or {}).get("weights")
    for k, (w, row) in enumerate(zip(weights_g, fitjson["weights"], strict=True)):
        col = colors[k % len(colors)]
        dw = f.extra["d_w_hz"][k]
        mine = [sp for sp in drive_sweeps if sp.weight_g == w] or [None]
        peak_tracked = False
        start = 0
        for sp in mine:
            t = conv[sp.table if sp is not None else f"damper_{w:g}g"]
            kind = sp.kind if sp is not None else "peak"
            repeat = sp.repeat if sp is not None else 0
            label = f"{w:g} g" + (f" repeat {repeat + 1}" if repeat else "") + (" (fixed frequency)"
                                                                             if kind == "fixed" else "")
            mk = "^" if kind == "fixed" else ("o" if repeat == 0 else "s")
            ax.loglog(t["drive_v"], t["detuning_hz"], mk, color=col, ms=3 if repeat == 0 else 4,
                      mfc=col if repeat == 0 else "none", label=label)
            if kind == "fixed" and lr is not None:
                # the exact fixed-frequency fit at the measured drives: data x exp(log residual)
                r = np.asarray(lr[k][start:start + len(t)])
                order = np.argsort(t["drive_v"].to_numpy())
                ax.loglog(t["drive_v"].to_numpy()[order], (t["detuning_hz"].to_numpy() * np.exp(r))[order], "--",
                          color=col, lw=1)
            peak_tracked |= kind == "peak"
            start += len(t)
        if peak_tracked:
            if exact_amp is not None:
                ax.loglog(v, dw * exact_amp(g * v / dw), "-", color=col, lw=1)
            else:
                ax.loglog(v, damper_on_detuning(v, g, dw, xi1, c, om, a1), "-", color=col, lw=1)
        for key, mk in (("slip_onset_drive_v", "v"), ("instability_drive_v", "^")):
            x = row[key]["value"]
            y = dw * (a1 if a1 is not None else float(model_a1(om, c)))
            ax.plot([x], [y], mk, color=col, ms=7, mfc="none")
    outliers = [o for o in (fitjson.get("outliers") or []) if o.get("x_is", "drive_v") == "drive_v"]
    if outliers:
        xs, ys = [], []
        for o in outliers:
            key = (table_files or {}).get(o["table"])
            t = off if o.get("weight_g") is None else conv.get(key or f"damper_{o['weight_g']:g}g")
            if t is None:
                continue
            k = int(np.argmin(np.abs(np.asarray(t["drive_v"], float) - o["x"])))
            xs.append(float(t["drive_v"].iloc[k]))
            ys.append(float(t["detuning_hz"].iloc[k]))
        ax.loglog(xs, ys, "x", color="C3", ms=9, mew=1.5, label=f"outliers (> 4 sigma, kept): {len(xs)}")
    ax.plot([], [], "kv", mfc="none", label="slip onset")
    ax.plot([], [], "k^", mfc="none", label="stability boundary")
    ax.set_xlabel("drive amplitude (V)")
    ax.set_ylabel("detuning (Hz)")
    ax.set_title("Response to the drive" + (", peak tracked in frequency" if all(sp.kind == "peak" for sp in
                                                                                 drive_sweeps) else ""))
    ax.legend(fontsize=7, ncol=2)
    return ax


def frequency_sweeps(ax, curves, outliers=()):
    """Damper-on frequency sweeps at one drive: measured and the exact fit, one colour per sweep."""
    for i, c in enumerate(curves):
        col = f"C{i % 10}"
        arrow = "up" if c["direction"] == "up" else "down"
        ax.plot(c["freq_hz"], c["measured_hz"], "o", color=col, ms=3,
                label=f"{c['weight_g']:g} g at {c['drive_v']:.3g} V, swept {arrow}")
        ax.plot(c["freq_hz"], c["fitted_hz"], "-", color=col, lw=1)
    pts = [o for o in outliers if o.get("x_is") == "freq_hz"]
    if pts:
        ys = []
        for o in pts:
            c = next((c for c in curves if c["table"] == o["table"]), None)
            if c is None:
                ys.append(np.nan)
                continue
            k = int(np.argmin(np.abs(np.asarray(c["freq_hz"]) - o["x"])))
            ys.append(c["measured_hz"][k])
        ax.plot([o["x"] for o in pts], ys, "x", color="C3", ms=9, mew=1.5, label="outliers (> 4 sigma, kept)")
    ax.set_xlabel("drive frequency (Hz)")
    ax.set_ylabel("detuning (Hz)")
    ax.set_title("Damper-on frequency sweeps at one drive: measured (points), exact fit (lines)")
    ax.legend(fontsize=7)
    return ax


def max_detuning_vs_weight(ax, fitjson, band, truth=None):
    """Plateau detuning against damper weight, measured and projected (Fig. 12 style)."""
    w = np.array([r["weight_g"] for r in fitjson["weights"]])
    y = np.array([r["plateau_hz"]["value"] for r in fitjson["weights"]])
    e = np.array([r["plateau_hz"]["stderr"] or 0 for r in fitjson["weights"]])
    ax.errorbar(w, y, yerr=e, fmt="o", label="fitted per weight")
    bw = np.array([r["weight_g"] for r in band])
    ax.plot(bw, [r["max_detuning_hz"] for r in band], "-", label="projection (proportional to weight)")
    ax.fill_between(bw, [r["max_detuning_hz_lo"] for r in band], [r["max_detuning_hz_hi"] for r in band],
                    alpha=0.3, label="95 % interval")
    if truth is not None:
        tw = [r["weight_g"] for r in truth["weights"]]
        ax.plot(tw, [r["plateau_hz_exact"] for r in truth["weights"]], "kx", label="truth (exact simulation)")
    ax.set_xlabel("damper weight (g)")
    ax.set_ylabel("maximum detuning in the damping-effective range (Hz)")
    ax.set_xlim(0, None)
    ax.set_ylim(0, None)
    ax.legend(fontsize=8)
    return ax


def master_curve(ax, shape, exact=None, exact_2d=None):
    """Analytic 1D and 2D maximum response against q, with the exact simulation (Figs. 4, 6)."""
    eps, p, xi1, xi2 = shape["eps"], shape["p"], shape["xi1"], shape["xi2"]
    q = np.geomspace(1e-3, 3, 600)
    ax.loglog(q, model.max_response(q, eps, p, xi1, xi2), "-", label="analytic 1D (Eqs. 4, 9)")
    ax.loglog(q, model.max_response_2d(q, eps, p, xi1, xi2), "--", label="analytic 2D (Eqs. 4, 20)")
    ax.loglog(q, model.damper_off_resonant_response(q, xi1), ":", color="gray", label="damper off, q/2xi1")
    if exact is not None:
        ax.loglog(exact["q"], exact["amplitude"], "o", ms=4, label="exact 1D simulation (peak over frequency)")
    if exact_2d is not None:
        ax.loglog(exact_2d["q"], exact_2d["amplitude"], "s", ms=4, mfc="none", label="exact 2D, circular drive")
    ax.set_ylim(1e-1, None)
    ax.set_xlabel("q = F / (phi_d mu N)")
    ax.set_ylabel("u = k1 U / (phi_d mu N)")
    ax.set_title("Master curve at the fitted parameters")
    ax.legend(fontsize=8)
    return ax


def microphonics_histogram(ax, rec):
    """Detuning probability with the Gaussian fit (Fig. 13 style)."""
    h = rec["histogram"]
    c, n, w = np.asarray(h["centres"]), np.asarray(h["counts"]), h["width"]
    total = n.sum() * w
    edges = np.concatenate([c - w / 2, [c[-1] + w / 2]])
    ax.stairs(n / total, edges, fill=True, alpha=0.6, label="record")  # one artist, not one bar per bin
    x = np.linspace(c.min(), c.max(), 400)
    s, m = rec["sigma_hz"], rec["mean_hz"]
    ax.plot(x, np.exp(-0.5 * ((x - m) / s) ** 2) / (s * np.sqrt(2 * np.pi)), "r-",
            label=f"Gaussian, sigma = {s:.3g} Hz")
    ax.set_xlabel("detuning (Hz)")
    ax.set_ylabel("probability density (1/Hz)")
    ax.set_title(rec["name"])
    ax.legend(fontsize=8)
    return ax


def microphonics_psd(ax, rec, f_cold=None):
    """Detuning spectrum with the peaks found (Fig. 14 style)."""
    f, p = np.asarray(rec["psd"]["f_hz"]), np.asarray(rec["psd"]["psd"])
    ax.semilogy(f[1:], p[1:], "-", lw=0.8)
    for pk in rec["peaks"]:
        ax.plot(pk["freq_hz"], pk["psd_hz2_per_hz"], "rv", ms=6)
    if f_cold:
        ax.axvline(f_cold, color="gray", ls="--", lw=0.8, label=f"cold common mode {f_cold:.1f} Hz (projected)")
        ax.legend(fontsize=8)
    ax.set_xlim(0, min(f.max(), 300))
    ax.set_xlabel("frequency (Hz)")
    ax.set_ylabel("PSD (Hz^2/Hz)")
    ax.set_title(rec["name"])
    return ax


def damper_choice(ax, choice):
    """Stability boundary against damper weight, the observed excitation, and the detuning it buys."""
    w = np.array([r["weight_g"] for r in choice["candidates"]])
    b = np.array([r["stability_boundary_force_n"] for r in choice["candidates"]])
    ax.plot(w, b * 1e3, "o-", label="stability boundary 4 phi_d mu N / pi")
    ax.axhline(choice["required_force_n"] * 1e3, color="r", ls="--",
               label=f"{choice['safety_factor']:g} x observed excitation")
    ax.set_xlabel("damper weight (g)")
    ax.set_ylabel("force at the tip (mN)")
    ax2 = ax.twinx()
    ax2.plot(w, [r["max_detuning_hz"] for r in choice["candidates"]], "s:", color="C2", label="maximum detuning")
    ax2.set_ylabel("maximum detuning (Hz)")
    lines = ax.get_legend_handles_labels()
    lines2 = ax2.get_legend_handles_labels()
    ax.legend(lines[0] + lines2[0], lines[1] + lines2[1], fontsize=8, loc="upper left")
    ax.set_title("Damper choice: detuning against stability")
    return ax


def operation_histogram(ax, op, record):
    """The record's detuning histogram against each weight's predicted one under the measured excitation (2D where
    computed, else 1D)."""
    meas = op.measured_histograms.get(record)
    if meas:
        ax.stairs(meas["density"], meas["edges_hz"], fill=True, alpha=0.35, color="gray", label="record")
    dim = max(op.dims or [1])
    for i, h in enumerate(sorted((h for h in op.histograms if h["record"] == record and h["dim"] == dim),
                                 key=lambda h: h["weight_g"])):
        ax.stairs(h["density"], h["edges_hz"], color=f"C{i}", lw=1.2,
                  label=f"{h['weight_g']:g} g" + (f" ({100 * h['outside_fraction']:.2g} % beyond)"
                                                  if h["outside_fraction"] > 1e-3 else ""))
    ax.set_yscale("log")
    ax.set_xlabel("detuning (Hz)")
    ax.set_ylabel("probability density (1/Hz)")
    ax.set_title(f"{record}: predicted ({dim}D) against the record")
    ax.legend(fontsize=7)
    return ax


def operation_scan(ax_rms, ax_slip, rows, record):
    """Detuning rms and slip fraction against the excitation scale, per weight (solid 2D, dashed 1D); ``rows``: the
    what-if's rows (operation.csv's, as dicts)."""
    rows = [r for r in rows if r["record"] == record]
    weights = sorted({r["weight_g"] for r in rows})
    for i, w in enumerate(weights):
        for dim, ls in ((1, "--"), (2, "-")):
            mine = sorted((r for r in rows if r["weight_g"] == w and r["dim"] == dim), key=lambda r: r["scale"])
            if not mine:
                continue
            sc = [r["scale"] for r in mine]
            label = f"{w:g} g" if dim == max(r["dim"] for r in rows) else None
            ax_rms.plot(sc, [r["rms_hz"] for r in mine], ls, marker="o", ms=3, color=f"C{i}", label=label)
            ax_slip.plot(sc, [100 * r["slip_fraction"] for r in mine], ls, marker="o", ms=3, color=f"C{i}",
                         label=label)
    from matplotlib.ticker import NullLocator

    scales = sorted({r["scale"] for r in rows})
    for ax in (ax_rms, ax_slip):
        ax.set_xscale("log")
        if scales:  # the scales simulated, each labelled (a log axis's own minor labels can skip the last)
            ax.set_xticks(scales, [f"{s:g}" for s in scales])
            ax.xaxis.set_minor_locator(NullLocator())
        ax.set_xlabel("excitation scale (x measured)")
    ax_rms.set_yscale("log")
    ax_rms.set_ylabel("detuning rms (Hz)")
    ax_slip.set_ylabel("time slipping (%)")
    dims = sorted({r["dim"] for r in rows})
    key = " (solid 2D, dashed 1D)" if dims == [1, 2] else f" ({dims[0]}D)" if dims else ""
    ax_rms.set_title(f"{record}: detuning{key}")
    ax_slip.set_title(f"{record}: slipping{key}")
    ax_slip.legend(fontsize=7, ncol=2)
    return ax_rms, ax_slip


def elliptical_path(ax, path):
    """Inner-conductor path under unequal drives: exact simulation against Eqs. 16 and 22 (Fig. 8 style)."""
    ax.plot(path.v, path.u, "-", label="exact 2D simulation (last period)")
    th = np.linspace(0, 2 * np.pi, 400)
    ax.plot(path.v_extent_analytic * np.cos(th), path.u_extent_analytic * np.sin(th), "--",
            label="analytic: circle (Eq. 16) + linear part (Eqs. 22, 23)")
    ax.set_aspect("equal")
    ax.set_xlabel("v")
    ax.set_ylabel("u")
    ax.set_title(f"Elliptical drive: q = {path.q:.3g}, dq = {path.dq:.3g}")
    ax.legend(fontsize=8, loc="lower right")
    return ax


def spectrogram(ax, rec, f_cold=None):
    """Detuning spectrogram (dB of Hz^2/Hz) with the projected cold mode marked: a mode that wanders or
    a line that comes and goes shows here."""
    sg = rec.get("spectrogram") or {}
    if not sg.get("db"):
        ax.text(0.5, 0.5, "no spectrogram", ha="center", va="center", transform=ax.transAxes)
        return ax
    t, f, db = np.asarray(sg["t_s"]), np.asarray(sg["f_hz"]), np.asarray(sg["db"])
    mesh = ax.pcolormesh(t, f, db, shading="nearest", cmap="viridis", vmin=np.percentile(db, 5), rasterized=True)
    ax.figure.colorbar(mesh, ax=ax, label="dB (Hz^2/Hz)", pad=0.01)
    if f_cold:
        ax.axhline(f_cold, color="w", ls="--", lw=0.8)
        ax.text(t[0], f_cold, f" cold mode {f_cold:.1f} Hz", color="w", va="bottom", fontsize=7)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("frequency (Hz)")
    ax.set_title(f"{rec['name']}: spectrogram")
    return ax


def survey_panel(ax_hist, ax_psd, rec, f_cold=None):
    """One cavity of the survey grid: histogram with its Gaussian, and the spectrum."""
    microphonics_histogram(ax_hist, rec)
    flag = " NON-GAUSSIAN" if (rec.get("gaussianity") or {}).get("non_gaussian") else ""
    ax_hist.set_title(f"{rec['name']}: rms {rec['rms_hz']:.2f} Hz{flag}", fontsize=8,
                      color="C3" if flag else "k")
    ax_hist.legend().set_visible(False)
    ax_hist.set_xlabel("detuning (Hz)", fontsize=7)
    ax_hist.set_ylabel("")
    microphonics_psd(ax_psd, rec, f_cold)
    if ax_psd.get_legend():
        ax_psd.get_legend().set_visible(False)
    ax_psd.set_title(rec["name"], fontsize=8)
    ax_psd.set_xlabel("frequency (Hz)", fontsize=7)
    ax_psd.set_ylabel("")
    for ax in (ax_hist, ax_psd):
        ax.tick_params(labelsize=6)
    return ax_hist, ax_psd


def loop_power_histogram(ax, loop, record):
    """The forward power's distribution under the RF loop, per weight at its design loaded Q (the first margin;
    the worst dimension computed), with the amplifier's limit."""
    hists = [h for h in loop["power_histograms"] if h["record"] == record and h["role"].startswith("margin")]
    if not hists:
        return ax
    role = sorted({h["role"] for h in hists})[0]
    dim = max(h["dim"] for h in hists)
    for i, h in enumerate(sorted((h for h in hists if h["role"] == role and h["dim"] == dim),
                                 key=lambda h: h["weight_g"])):
        ax.stairs(h["density"], h["edges_w"], color=f"C{i}", lw=1.2, label=f"{h['weight_g']:g} g")
    ax.axvline(loop["settings"]["amplifier_max_w"], color="k", ls=":", lw=1, label="amplifier limit")
    ax.set_yscale("log")
    ax.set_xlabel("forward power (W)")
    ax.set_ylabel("probability density (1/W)")
    ax.set_title(f"{record}: forward power ({role}, {dim}D)", fontsize=10)
    ax.legend(fontsize=7)
    return ax


def loop_episode(ax_phase, ax_power, episode, amplifier_w):
    """A lock-loss episode: the phase and amplitude errors and the forward power around it."""
    import numpy as np

    t = episode["t0_s"] + np.arange(len(episode["phase_deg"])) / episode["fs_hz"]
    ax_phase.plot(t, episode["phase_deg"], lw=1, label="phase error (deg)")
    ax_phase.plot(t, 100 * np.asarray(episode["amplitude_error"]), lw=1, label="amplitude error (%)")
    ax_phase.axvspan(episode["start_s"], episode["end_s"], color="C3", alpha=0.15, label="out of lock")
    ax_phase.set_ylabel("error")
    ax_phase.legend(fontsize=7)
    ax_phase.set_title(f"{episode['record']}, {episode['weight_g']:g} g ({episode['dim']}D), Q_L "
                       f"{episode['loaded_q']:.3g}: a lock loss (realisation {episode['realisation']})")
    ax_power.plot(t, episode["forward_power_w"], lw=1, color="C2")
    ax_power.axhline(amplifier_w, color="k", ls=":", lw=1)
    ax_power.set_xlabel("time (s)")
    ax_power.set_ylabel("forward power (W)")
    return ax_phase
