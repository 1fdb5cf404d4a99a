"""The decision from the what-if's rows: per margin the one weight to machine for every cavity, and each cavity's
own, by the excursions beyond the loaded half-bandwidth per hour (with their intervals) and the control of the
motion at the safety factor; undecided where an interval straddles the limit."""

from benchfit.operation.excursions import per_hour_text

#: a weight's motion counts as controlled when it is beyond 1.25 times the plateau at most this share of the time;
#: and, where a row has no excursion rate (a run made before), the share of time beyond the half-bandwidth the
#: loop can ride out
LOCK_LOSS_MAX = 1e-3


def _rate_state(mine, m, max_rate):
    """("passes" | "undecided" | "fails", the worst row, its rate, lo, hi) of a weight's rows on the excursion rate
    at margin m: passes when every row's 95 % interval is below ``max_rate`` per hour, fails when one row's is
    above it, undecided otherwise (an interval straddles the limit: more realisations would decide)."""
    key = f"excursions_per_hour_m{m:g}"
    if not all(key in r for r in mine):
        return None
    lo_k, hi_k = f"excursions_per_hour_lo_m{m:g}", f"excursions_per_hour_hi_m{m:g}"
    worst = max(mine, key=lambda r: (r[lo_k], r[hi_k]))
    if worst[lo_k] > max_rate:
        state = "fails"
    elif max(r[hi_k] for r in mine) <= max_rate:
        state = "passes"
    else:
        state = "undecided"
        worst = max(mine, key=lambda r: r[hi_k])
    return state, worst, worst[key], worst[lo_k], worst[hi_k]


def _judge(at, power, m, safety, max_rate=None):
    """Every weight's verdict on the rows ``at`` the safety factor (worst over their records and dimensions) at
    margin ``m``, and the passing weight needing the least forward power (None when none passes).

    A weight keeps the loop locked when its excursions beyond the half-bandwidth per hour are below ``max_rate``
    with 95 % confidence in every row (:func:`_rate_state`; rows made before the rates existed: beyond the
    half-bandwidth at most LOCK_LOSS_MAX of the time) and its motion stays controlled; one whose interval
    straddles the limit is undecided within the precision and is not recommended."""
    key = f"over_bandwidth_fraction_m{m:g}"
    verdicts = []
    for w in sorted({r["weight_g"] for r in at}):
        mine = [r for r in at if r["weight_g"] == w]
        over = max(r[key] for r in mine)
        unc = max(r["uncontrolled_fraction"] for r in mine)
        rate = _rate_state(mine, m, max_rate) if max_rate is not None else None
        if rate is not None:
            state, worst = rate[0], rate[1]
        else:
            state = "passes" if over <= LOCK_LOSS_MAX else "fails"
            worst = max(mine, key=lambda r: (r[key], r["uncontrolled_fraction"]))
        controlled = unc <= LOCK_LOSS_MAX
        if not controlled:
            state = "fails"
            worst = max(mine, key=lambda r: r["uncontrolled_fraction"])
        v = {"weight_g": w, "passes": state == "passes", "state": state, "over_bandwidth_fraction": over,
             "uncontrolled_fraction": unc, "worst_record": worst["record"], "worst_dim": worst.get("dim", 1),
             "p99_hz": max(r["p99_hz"] for r in mine),
             "forward_power_w": power[(w, m)]["forward_power_w"],
             "loaded_bandwidth_hz": power[(w, m)]["loaded_bandwidth_hz"]}
        if rate is not None:
            v.update({"excursions_per_hour": rate[2], "excursions_per_hour_lo": rate[3],
                      "excursions_per_hour_hi": rate[4], "max_excursions_per_hour": max_rate})
        if not controlled:
            v["lacks"] = f"not controlled {100 * unc:.2g} % of the time"
        elif rate is not None and state != "passes":
            v["lacks"] = (f"{'loses lock' if state == 'fails' else 'undecided within the precision'}: "
                          f"{per_hour_text(rate[2])} excursions per hour beyond its half-bandwidth (95 %: "
                          f"{per_hour_text(rate[3])} .. {per_hour_text(rate[4])}; at most {max_rate:g})")
        elif state != "passes":
            v["lacks"] = (f"loses lock: beyond its half-bandwidth {100 * over:.2g} % of the time (at most "
                          f"{100 * LOCK_LOSS_MAX:g} %)")
        verdicts.append(v)
    passing = [v for v in verdicts if v["passes"]]
    best = min(passing, key=lambda v: (v["forward_power_w"], v["weight_g"])) if passing else None
    for v in verdicts:
        if v is best:
            v["why"] = "recommended: the least forward power of the weights that keep the loop locked"
        elif not v["passes"]:
            v["why"] = (f"{v['lacks']} in {v['worst_record']} ({v['worst_dim']}D) at {safety:g} times the measured "
                        "excitation")
        else:
            v["why"] = (f"keeps the loop locked but needs {v['forward_power_w']:.4g} W against "
                        f"{best['forward_power_w']:.4g} W")
    return verdicts, best


def recommend(rows, projection_rows, installed_g, safety, left_out=(), max_rate=None):
    """Per margin, the one weight to machine for every cavity: of those whose predicted detuning, under the
    excitation times the safety factor, stays within its loaded half-bandwidth (excursions beyond it below
    ``max_rate`` per hour with 95 % confidence in the worst record, :func:`_judge`) and whose motion stays
    controlled, the one needing the least forward power; and why each other lost, or that it is undecided.

    ``left_out``: records whose spectrum does not show the mode (no rows): the decision says so, and with no record
    left no weight is recommended."""
    by_margin = {}
    power = {(r["weight_g"], r["margin"]): r for r in projection_rows}
    at = [r for r in rows if r["scale"] == safety]
    n_records = len({r["record"] for r in at})
    for m in sorted({r["margin"] for r in projection_rows}):
        verdicts, best = _judge(at, power, m, safety, max_rate)
        today = next((v for v in verdicts if v["weight_g"] == installed_g), None)
        if verdicts:
            summary = _summary(best, today, m, safety, verdicts)
            if left_out:
                its = "its" if len(left_out) == 1 else "their"
                summary += (f" (from the other records: {', '.join(left_out)} left out, {its} spectrum does not show "
                            "the mode)")
        else:
            summary = (f"no weight recommended: no record shows the mode ({', '.join(left_out)}: see the excitation "
                       "checks)" if left_out else "no weight recommended: no prediction at the safety factor")
        by_margin[f"{m:g}"] = {"margin": m, "safety_factor": safety,
                               "recommended_g": best["weight_g"] if best else None, "candidates": verdicts,
                               "installed": today, "left_out": list(left_out), "summary": summary,
                               "n_cavities": n_records,
                               "total_forward_power_w": best["forward_power_w"] * n_records if best else None}
    return by_margin


def recommend_per_record(rows, projection_rows, safety, max_rate=None):
    """Per margin and record, the weight that cavity needs (the passing one of least forward power under its own
    excitation times the safety factor), or what it lacks; and the forward power of the string so equipped."""
    power = {(r["weight_g"], r["margin"]): r for r in projection_rows}
    at = [r for r in rows if r["scale"] == safety]
    out = {}
    for m in sorted({r["margin"] for r in projection_rows}):
        per = {}
        for record in sorted({r["record"] for r in at}):
            verdicts, best = _judge([r for r in at if r["record"] == record], power, m, safety, max_rate)
            cheaper = _undecided_below(verdicts, best)
            if best is not None:
                verdict = (f"the {best['weight_g']:g} g damper, {best['forward_power_w']:.4g} W forward (within its "
                           f"{best['loaded_bandwidth_hz']:.3g} Hz bandwidth at {safety:g} times the excitation)")
                if cheaper:
                    verdict += f"; {_undecided_text(cheaper)}"
            elif cheaper:
                verdict = f"undecided within the precision: {_undecided_text(cheaper)}"
            else:
                near = min(verdicts, key=lambda v: (v["over_bandwidth_fraction"], v["uncontrolled_fraction"]))
                verdict = (f"no candidate keeps it locked at {safety:g} times its excitation; the nearest, "
                           f"{near['weight_g']:g} g, {near['lacks']}: it needs a heavier damper or a wider bandwidth")
            per[record] = {"recommended_g": best["weight_g"] if best else None,
                           "forward_power_w": best["forward_power_w"] if best else None, "verdict": verdict,
                           "summary": f"{record}: {verdict}", "candidates": verdicts}
        decided = [v for v in per.values() if v["recommended_g"] is not None]
        out[f"{m:g}"] = {"margin": m, "safety_factor": safety, "records": per,
                         "total_forward_power_w": sum(v["forward_power_w"] for v in decided) if decided else None,
                         "without_a_weight": [k for k, v in per.items() if v["recommended_g"] is None]}
    return out


def _undecided_below(verdicts, best):
    """The undecided weights that would need less forward power than ``best`` (all undecided ones without one)."""
    return [v for v in verdicts if v.get("state") == "undecided"
            and (best is None or v["forward_power_w"] < best["forward_power_w"])]


def _undecided_text(undecided):
    v = min(undecided, key=lambda v: v["forward_power_w"])
    return (f"the {v['weight_g']:g} g damper ({v['forward_power_w']:.4g} W) might do: its excursions, "
            f"{per_hour_text(v['excursions_per_hour_lo'])} .. {per_hour_text(v['excursions_per_hour_hi'])} per hour in "
            f"{v['worst_record']} ({v['worst_dim']}D), straddle the limit of {v['max_excursions_per_hour']:g} "
            f"(more realisations would decide)")


def _summary(best, today, margin, safety, verdicts=()):
    cheaper = _undecided_below(verdicts, best)
    if best is None:
        if cheaper:
            return (f"undecided within the precision at {safety:g} times the measured excitation with margin "
                    f"{margin:g}: no candidate is sure to keep the loop locked; {_undecided_text(cheaper)}")
        return (f"no candidate keeps the loop locked at {safety:g} times the measured excitation with margin "
                f"{margin:g}: widen the bandwidth, or look for heavier dampers")
    text = (f"machine the {best['weight_g']:g} g damper: at {safety:g} times the excitation measured online its "
            f"detuning stays within the {best['loaded_bandwidth_hz']:.3g} Hz loaded bandwidth (margin {margin:g}"
            + (f"; fewer than {best['max_excursions_per_hour']:g} excursions beyond it per hour, 95 %"
               if "max_excursions_per_hour" in best else "")
            + f"; 99 % of the time within {best['p99_hz']:.3g} Hz), for {best['forward_power_w']:.4g} W forward")
    if today is not None and today is not best:
        text += (f", against {today['forward_power_w']:.4g} W with today's {today['weight_g']:g} g "
                 f"({today['loaded_bandwidth_hz']:.3g} Hz bandwidth)")
    if cheaper:
        text += f"; {_undecided_text(cheaper)}"
    return text

