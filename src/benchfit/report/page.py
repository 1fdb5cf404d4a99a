"""A report document (a title and sections of rows, each with its figure) as Markdown and as self-contained HTML,
and the number formats every section uses. Text from the configuration is escaped in both."""

import base64
import html
import math
import re
from pathlib import Path


def _fmt(x, digits=4):
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "n/a"
    return f"{x:.{digits}g}"


def _pm(p, digits=4):
    if p.get("fixed"):
        return f"{_fmt(p['value'], digits)} (fixed{': ' + p['note'] if p.get('note') else ''})"
    return f"{_fmt(p['value'], digits)} ± {_fmt(p.get('stderr'), 2)}"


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
