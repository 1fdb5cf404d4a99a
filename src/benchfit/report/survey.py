"""The microphonics survey as figures and pages: a grid of cavities (histogram and spectrum, eight a page),
a page per cavity (spectrogram, histogram, spectrum and the numbers), and the survey table worst first.

Used by the campaign report and by ``benchfit microphonics ... --grid --out DIR``.
"""

import json
import re
from pathlib import Path

from benchfit.microphonics.survey import survey_table
from benchfit.report import figures
from benchfit.report.page import _html, _markdown

PER_PAGE = 8


def _safe(name):
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", str(name))[:60] or "record"


def file_stems(names):
    """A file stem per record name, each different: names that differ only in characters a file name cannot keep
    ("p q" and "p_q") get a numbered suffix, so that no cavity's page shows another's figures."""
    out, taken = {}, set()
    for name in names:
        stem, k = _safe(name), 2
        while stem.lower() in taken:  # case-insensitive file systems too
            stem, k = f"{_safe(name)}_{k}", k + 1
        taken.add(stem.lower())
        out[name] = stem
    return out


def _fmt(x, digits=4):
    import math

    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "n/a"
    return f"{x:.{digits}g}"


def survey_jobs(records, f_cold):
    """The survey's figures as render jobs: grid pages of eight cavities, then a page per cavity, worst first."""
    from benchfit.report.render import FigureJob

    jobs = []
    table = survey_table(records)
    order = {n: k for k, n in enumerate(table["cavity"])} if not table.empty else {}
    recs = sorted(records, key=lambda r: order.get(r["name"], 0))  # worst first, like the table
    for page, start in enumerate(range(0, len(recs), PER_PAGE), start=1):
        chunk = recs[start:start + PER_PAGE]
        rows = (len(chunk) + 1) // 2

        def grid(fig, chunk=chunk, rows=rows):
            fig.subplots_adjust(left=0.05, right=0.99, bottom=0.12 / rows ** 0.5, top=1 - 0.08 / rows ** 0.5,
                                wspace=0.3, hspace=0.6)
            for i, rec in enumerate(chunk):
                r, c = divmod(i, 2)
                k = 4 * r + 2 * c
                figures.survey_panel(fig.add_subplot(rows, 4, k + 1), fig.add_subplot(rows, 4, k + 2), rec, f_cold)

        # a fixed layout: constrained layout doubles the cost
        jobs.append(FigureJob(f"grid:{page}", f"survey_grid_{page:02d}", grid, (11.0, 2.3 * rows), None,
                              extra={"cost": 0.5 * len(chunk)}))
    stems = file_stems([r["name"] for r in recs])
    for rec in recs:
        def page(fig, rec=rec):
            axes = fig.subplot_mosaic([["spectrogram", "spectrogram"], ["histogram", "spectrum"]],
                                      gridspec_kw={"left": 0.08, "right": 0.97, "bottom": 0.08, "top": 0.95,
                                                   "hspace": 0.35, "wspace": 0.25})
            figures.spectrogram(axes["spectrogram"], rec, f_cold)
            figures.microphonics_histogram(axes["histogram"], rec)
            figures.microphonics_psd(axes["spectrum"], rec, f_cold)

        jobs.append(FigureJob(f"cavity:{rec['name']}", f"cavity_{stems[rec['name']]}", page, (9.0, 6.5), None,
                              extra={"cost": 1.0}))
    return jobs


def survey_figures(d: Path, records, f_cold, workers=None):
    """Grid pages and per-cavity figures into ``d/figures``, rendered concurrently; returns {key: png path}."""
    from benchfit.report.render import render

    return render(survey_jobs(records, f_cold), d, workers)


def survey_sections(records, figs):
    """Report sections: the survey table (worst first), the grid pages, a page per cavity."""
    table = survey_table(records)
    head = ("cavity", "rms (Hz)", "sigma (Hz)", "99 % (Hz)", "peak (Hz)", "dominant peaks", "regime",
            "margin to slip onset", "Gaussian?")
    rows = [head] + [(r.cavity, _fmt(r.rms_hz), _fmt(r.sigma_hz), _fmt(r.p99_hz), _fmt(r.peak_hz), r.dominant_peaks,
                      r.regime or "n/a", _fmt(r.margin_to_slip_onset, 3),
                      "NO: " + r.non_gaussian_reasons if r.non_gaussian else "yes")
                     for r in table.itertuples()]
    sections = [("Survey: every cavity, worst first", None, rows)]
    pages = sorted(k for k in figs if k.startswith("grid:"))
    for k in pages:
        page = int(k.split(":")[1])
        lo, hi = (page - 1) * PER_PAGE + 1, min(page * PER_PAGE, len(records))
        sections.append((f"Survey grid, cavities {lo}-{hi} (histogram and spectrum)", k,
                         [("cavities", ", ".join(table["cavity"][lo - 1:hi]))]))
    by_name = {r["name"]: r for r in records}
    for name in table["cavity"]:
        r = by_name[name]
        g = r.get("gaussianity") or {}
        pl = r.get("placement") or {}
        peaks = "; ".join(f"{p['freq_hz']:.2f} Hz {p.get('kind', '')} (width {p.get('width_hz', 0):.2g} Hz)"
                          for p in r.get("peaks") or [])
        rows = [("rms / Gaussian sigma (Hz)", f"{_fmt(r['rms_hz'])} / {_fmt(r['sigma_hz'])}"),
                ("99 % / 99.9 % / peak (Hz)", f"{_fmt(r['p99_hz'])} / {_fmt(r['p999_hz'])} / {_fmt(r['peak_hz'])}"),
                ("spectral peaks", peaks or "none"),
                ("Gaussian?", ("no: " + "; ".join(g.get("reasons") or [])) if g.get("non_gaussian") else
                 f"yes (skewness {_fmt(g.get('skewness'), 2)}, excess kurtosis {_fmt(g.get('excess_kurtosis'), 2)}, "
                 f"{_fmt(g.get('n_effective'), 3)} effective samples)"),
                ("regime on the installed damper's bench curve", pl.get("regime", "not placed (no bench run)")),
                ("margin to slip onset", _fmt(pl.get("margin_to_slip_onset"), 3)),
                ("record", f"{_fmt(r['duration_s'])} s at {_fmt(r['sample_rate_hz'])} samples/s"
                           + (f", decimated by {r['decimation']}" if r.get("decimation", 1) > 1 else ""))]
        sections.append((f"Cavity {name}", f"cavity:{name}", rows))
    return sections


def check_survey_folder(out: Path):
    """A survey's folder may be new, empty or an earlier survey (which it replaces); anything else is refused."""
    from benchfit.errors import ParameterError

    out = Path(out)
    if out.exists() and not (out.is_dir() and ((out / "survey.json").is_file() or not any(out.iterdir()))):
        raise ParameterError(f"--out {out}: exists and is not a benchfit survey folder (no survey.json): choose a "
                             "new folder; a survey replaces its folder whole")


def write_survey(out: Path, records, f_cold=None, title="benchfit microphonics survey"):
    """survey.csv, survey.json, the figures and a self-contained survey.html as the folder ``out``.

    The survey is written into a hidden folder beside ``out`` and replaces it whole when complete: an interrupted
    survey leaves nothing, and a second survey into the same folder leaves none of the first's files (a smaller
    one used to keep the larger one's figures). A folder that is not a benchfit survey is never replaced."""
    import os
    import shutil

    out = Path(out)
    check_survey_folder(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.tmp-{os.getpid()}")
    old = out.with_name(f".{out.name}.old-{os.getpid()}")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    try:
        _write_survey(tmp, records, f_cold, title)
        if out.exists():
            out.rename(old)
        tmp.rename(out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        if old.exists() and not out.exists():
            old.rename(out)
        raise
    shutil.rmtree(old, ignore_errors=True)
    return out


def _write_survey(out: Path, records, f_cold, title):
    records = [r if isinstance(r, dict) else r.to_dict(with_arrays=True) for r in records]
    table = survey_table(records)
    table.to_csv(out / "survey.csv", index=False, float_format="%.6g")
    lean = [{k: v for k, v in r.items() if k not in ("histogram", "psd", "spectrogram")} for r in records]
    (out / "survey.json").write_text(json.dumps({"records": lean, "worst_first": table["cavity"].tolist(),
                                                 "non_gaussian": table.loc[table.non_gaussian, "cavity"].tolist()},
                                                indent=2, allow_nan=False, default=float))
    figs = survey_figures(out, records, f_cold)
    doc = {"title": title, "sections": survey_sections(records, figs)}
    (out / "survey.html").write_text(_html(doc, figs), encoding="utf-8")
    (out / "survey.md").write_text(_markdown(doc, figs), encoding="utf-8")
    return out
