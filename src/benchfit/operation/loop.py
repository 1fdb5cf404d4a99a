"""The RF loop under each candidate damper at the safety factor, and the decision in an operator's units.

The Monte Carlo (:mod:`benchfit.operation.montecarlo`) keeps the first realisations' detuning of every (record,
weight, dim) at the safety factor; :func:`run_loop_cases` runs :mod:`benchfit.rfloop` on them: the least-power
loaded Q of ``rf.loaded_q_range`` is searched once per distinct detuning (dampers that stayed stuck share one: the
same force realisations through the same linear system), and at each weight's design loaded Q (the projection's
bandwidth for each margin) the power needed and the figures. :func:`loop_summary` gathers them per cavity (each
record) and per weight: how much amplifier power each damper needs to keep lock, against today's.
"""

import math
from dataclasses import dataclass

import numpy as np

from benchfit.pools import process_pool

#: the columns of operation_loop.csv, in order (the output contract first)
LOOP_COLUMNS = ("record", "weight_g", "dim", "loaded_q", "amplitude_error_rms", "phase_error_rms_deg",
                "forward_power_mean_w", "forward_power_p999_w", "forward_power_max_w", "saturation_fraction",
                "lock_losses_per_hour", "lock_losses_per_hour_lo", "lock_losses_per_hour_hi", "role", "margin",
                "amplifier_max_w", "power_needed_w", "lock_losses", "simulated_hours", "stuck")


@dataclass
class LoopCase:
    """One (record, weight, dim) at the safety factor: its detuning realisations and design loaded Q per margin."""

    record: str
    weight_g: float
    dim: int
    fs: float
    detunings: list
    stuck: bool  # every realisation stayed stuck (the detuning is the linear stuck response)
    design_qls: dict


def _same(a, b):
    return len(a) == len(b) and all(x.shape == y.shape and np.allclose(x, y, rtol=1e-9, atol=1e-12 * (
        float(np.max(np.abs(y))) or 1.0)) for x, y in zip(a, b, strict=True))


def _stored(result):
    from benchfit.operation.memo import encode

    return encode(result), {}


def _loaded(doc, _arrays):
    from benchfit.operation.memo import decode

    return decode(doc)


def _search(task):
    """The least-power loaded Q of one set of realisations, from the what-if's cache when an earlier run found it."""
    from benchfit.operation.memo import cached_doc
    from benchfit.rfloop.need import Realisations, best_loaded_q

    dets, fs, rfc, s = task
    return cached_doc("operation-loop-search", {"detunings": dets, "fs": fs, "cavity": rfc, "settings": s},
                      lambda: best_loaded_q(Realisations(dets, fs, rfc, s)), _stored, _loaded)[0]


def _assess(task):
    """:func:`benchfit.rfloop.need.assess` of one case, from the what-if's cache when an earlier run made it."""
    from benchfit.operation.memo import cached_doc
    from benchfit.rfloop.need import Realisations, assess

    dets, fs, rfc, s, design, search = task
    inputs = {"detunings": dets, "fs": fs, "cavity": rfc, "settings": s, "design": design, "search": search}
    return cached_doc("operation-loop-assess", inputs, lambda: assess(Realisations(dets, fs, rfc, s), design, search),
                      _stored, _loaded)[0]


def _map(fn, tasks, workers):
    if workers is None:
        from benchfit.cpus import available_cpus

        workers = available_cpus()
    if workers <= 1 or len(tasks) < 2:
        return [fn(t) for t in tasks]
    with process_pool(workers) as pool:
        return list(pool.map(fn, tasks))


def run_loop_cases(cases, rfc, settings, workers=None):
    """The loop for every case: [(record, weight, dim, stuck, rfloop.need.assess result)]."""
    if not cases:
        return []
    from benchfit.rfloop.fastpath import exact_response
    from benchfit.rfloop.settings import make_loop

    # the kernel compiled (or loaded) here, before the workers fork
    exact_response(np.zeros(4), make_loop(rfc, settings, settings.loaded_q_range[0], 1000.0))
    groups, of = [], []
    for c in cases:
        for g, rep in enumerate(groups):
            if c.stuck and rep.stuck and rep.record == c.record and rep.dim == c.dim and _same(rep.detunings,
                                                                                                 c.detunings):
                of.append(g)
                break
        else:
            of.append(len(groups))
            groups.append(c)
    searches = _map(_search, [(g.detunings, g.fs, rfc, settings) for g in groups], workers)
    results = _map(_assess, [(c.detunings, c.fs, rfc, settings, c.design_qls, searches[g])
                             for c, g in zip(cases, of, strict=True)], workers)
    return [(c.record, c.weight_g, c.dim, c.stuck, r) for c, r in zip(cases, results, strict=True)]


def loop_summary(results, rfc, settings, safety, installed_g, realisations=None, verdicts=None):
    """operation_loop.json: the rows of operation_loop.csv; per record and weight the best loaded Q and the power
    needed there, and at each margin's design loaded Q (the worst dimension); per record and margin the damper
    needing the least amplifier, against today's; and per weight and margin the worst record's need (one weight in
    every cavity)."""
    rows, hists, episode, per = [], [], None, {}
    for name, w, dim, stuck, res in results:
        for r in res["rows"]:
            rows.append({"record": name, "weight_g": w, "dim": dim, "stuck": stuck, **r})
        for role, h in res["power_histograms"].items():
            hists.append({"record": name, "weight_g": w, "dim": dim, "role": role, **h})
        if episode is None and res["episode"] is not None:
            episode = {"record": name, "weight_g": w, "dim": dim, **res["episode"]}
        per.setdefault(name, {}).setdefault(w, []).append((dim, stuck, res))
    per_record, decisions = {}, {}
    margins = sorted({r["margin"] for r in rows if r["margin"] is not None})
    for name, by_w in per.items():
        per_record[name] = {}
        for w, entries in sorted(by_w.items()):
            by_margin = {}
            for m in margins:
                need = [_need_at(res, m) for _, _, res in entries]
                by_margin[f"{m:g}"] = None if any(x is None for x in need) else max(need)
            best = [(dim, res["best_loaded_q"], res["amplifier_power_needed_w"]) for dim, _, res in entries]
            worst = max(best, key=lambda b: math.inf if b[2] is None else b[2])
            per_record[name][f"{w:g}"] = {
                "stuck": all(st for _, st, _ in entries), "power_needed_by_margin": by_margin,
                "best_loaded_q": worst[1], "amplifier_power_needed_w": worst[2], "worst_dim": worst[0],
                "by_dim": [{"dim": dim, "best_loaded_q": res["best_loaded_q"],
                            "amplifier_power_needed_w": res["amplifier_power_needed_w"], "search": res["search"],
                            "simulated_hours": res["simulated_hours"], "reach_per_hour": res["reach_per_hour"]}
                           for dim, _, res in entries]}
        decisions[name] = _record_decision(name, per_record[name], margins, installed_g, safety,
                                           {m: (verdicts or {}).get((name, m)) for m in margins},
                                           settings.amplifier_max_w)
    needed = []
    for w in sorted({r[1] for r in results}):
        for m in margins:
            vals = [(name, per_record[name][f"{w:g}"]["power_needed_by_margin"][f"{m:g}"]) for name in per_record
                    if f"{w:g}" in per_record[name]]
            unmet = [n for n, v in vals if v is None]
            worst = max(vals, key=lambda v: math.inf if v[1] is None else v[1])
            needed.append({"weight_g": w, "margin": m, "amplifier_power_needed_w": None if unmet else worst[1],
                           "worst_record": worst[0], "no_power_holds_lock_in": unmet, "installed": w == installed_g})
    return {"rows": rows, "per_record": per_record, "decision_per_record": decisions,
            "needed_per_weight": needed, "settings": {**settings.to_dict(), "realisations": realisations},
            "cavity": {"f_r_hz": rfc.f_r_hz, "v_acc_v": rfc.v_acc_v, "r_over_q_ohm": rfc.r_over_q_ohm, "q0": rfc.q0,
                       "dissipation_w": rfc.dissipation_w()},
            "safety_factor": safety, "installed_weight_g": installed_g, "episode": episode,
            "power_histograms": hists,
            "reach_per_hour": max((res["reach_per_hour"] for *_, res in results), default=None),
            "summary": [d["summary"] for name in sorted(decisions) for d in decisions[name].values()]}


def _need_at(res, margin):
    return next(r["power_needed_w"] for r in res["rows"] if r["margin"] == margin)


def _record_decision(name, by_weight, margins, installed_g, safety, verdicts, amplifier_w):
    """Per margin, the damper needing the least amplifier power to keep lock in this cavity among those the Monte
    Carlo passes there (``verdicts``: margin -> {weight: passes}, or None to take every weight whose loop holds),
    and what it saves against today's."""
    out = {}
    today = by_weight.get(f"{installed_g:g}")
    for m in margins:
        key = f"{m:g}"
        ok_mc = verdicts.get(m)
        ok = [(float(w), v) for w, v in by_weight.items() if v["power_needed_by_margin"][key] is not None
              and (ok_mc is None or ok_mc.get(float(w), False))]
        if not ok:
            out[key] = {"margin": m, "weight_g": None, "power_needed_w": None, "saving_vs_installed_w": None,
                        "summary": f"{name}, margin {m:g}: no candidate to size the amplifier for: none both keeps "
                                   f"its detuning within its bandwidth (the Monte Carlo's verdict) and holds lock at "
                                   f"some amplifier power at {safety:g} times the measured excitation"}
            continue
        w, v = min(ok, key=lambda x: (x[1]["power_needed_by_margin"][key], x[0]))
        p = v["power_needed_by_margin"][key]
        text = (f"{name}, margin {m:g}: the {w:g} g damper needs {p:.4g} W of amplifier to keep lock at "
                f"{safety:g} times the measured excitation")
        if p > amplifier_w:
            text += f" (more than the {amplifier_w:g} W amplifier)"
        saving = None
        if today is not None and w != installed_g and today["power_needed_by_margin"][key] is not None:
            saving = today["power_needed_by_margin"][key] - p
            text += (f", {saving:.3g} W less than today's {installed_g:g} g "
                     f"({today['power_needed_by_margin'][key]:.4g} W)")
        out[key] = {"margin": m, "weight_g": w, "power_needed_w": p, "saving_vs_installed_w": saving,
                    "within_amplifier": p <= amplifier_w, "summary": text}
    return out
