"""What the damper fit reports beside its parameters: the points far from it (listed, never dropped) and each
repeated sweep's fitted gain."""

import numpy as np

from benchfit.fits.residuals import _noise_scale, _Prepared, _standardised

#: a point whose standardised residual exceeds this is listed as an outlier (never dropped)
OUTLIER_SIGMA = 4.0


def _flag_outliers(data, fit, res):
    """List the points whose residual, in units of the data's own (robust) noise, exceeds OUTLIER_SIGMA."""
    prep = _Prepared.of(data)
    raw = _standardised(prep, fit.extra["log_residuals"])
    noise = getattr(res, "benchfit_noise", None) or _noise_scale(raw, res.nvarys, data.loss)
    z = raw / noise
    sizes = [prep.off_v.size] + [c[0].size for c in prep.curves]
    blocks = np.split(z, np.cumsum(sizes)[:-1])
    out = []
    n_off = prep.off_v.size
    sources = [(np.full(n_off, data.off_table, dtype=object), None, data.off_lines, prep.off_v, data.off_reading_v,
                np.zeros(n_off, bool))]
    for w in data.weights:
        freq_points = w.kinds() == "frequency"
        x = np.asarray(w.drive_v, float).copy()
        if freq_points.any() and w.freq_hz is not None:
            x[freq_points] = np.asarray(w.freq_hz, float)[freq_points]
        tables = w.tables() if (w.sweeps or w.table) else np.full(x.size, f"damper_{w.weight_g:g}g", dtype=object)
        sources.append((tables, w.weight_g, w.lines, x, w.reading_v, freq_points))
    for (tables, weight, lines, x, reading, is_freq), zb in zip(sources, blocks, strict=True):
        for i in np.flatnonzero(np.abs(zb) > OUTLIER_SIGMA):
            line = lines[i] if lines is not None else None
            out.append({"table": str(tables[i]), "line": int(line) if line is not None and line >= 0 else None,
                        "x": float(x[i]), "x_is": "freq_hz" if is_freq[i] else "drive_v",
                        "reading_v": float(reading[i]) if reading is not None else None,
                        "residual_sigma": float(zb[i]), "weight_g": weight})
    fit.extra["outliers"] = out
    fit.extra["outlier_mask"] = {"off": (np.abs(blocks[0]) > OUTLIER_SIGMA).tolist(),
                                 "weights": [(np.abs(b) > OUTLIER_SIGMA).tolist() for b in blocks[1:]]}
    fit.extra["loss"] = data.loss
    fit.extra["residual_noise_scale"] = noise


def _repeats(data, fit):
    """Each repeated drive sweep: its weight, table and fitted relative gain (the first sweep has gain 1)."""
    out = []
    for w in data.weights:
        for s in w.sweep_list():
            if s.gain is None:
                continue
            p = fit.params.get(f"gain{s.gain}")
            out.append({"weight_g": w.weight_g, "table": s.table, "gain_index": s.gain,
                        "gain": p.value if p is not None else None, "gain_stderr": p.stderr if p is not None else None,
                        "prior_rel": data.gain_prior_rel})
    return out
