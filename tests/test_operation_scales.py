"""The scales found by bisection (operation/scales.py, issue 27 item 4): on figures with known crossings, and on
a Monte Carlo whose slip onset a finer scan confirms."""

import math
from types import SimpleNamespace

import pytest

from benchfit.operation.scales import MAX_EVALUATIONS, TOLERANCE, criteria, find_scales
from tests.test_operation_mc import _mu_n
from tests.test_operation_mc import cold as cold  # noqa: F401  (the fixture)


def _fake(slip_from, unc_from, rate_from):
    """A prediction whose figures cross their thresholds at the given scales (smoothly, as a Monte Carlo's do)."""

    def evaluate(scale):
        return SimpleNamespace(scale=scale, slip_fraction=0.01 * (scale / slip_from) ** 3,
                               uncontrolled_fraction=0.01 * (scale / unc_from) ** 2,
                               excursions_per_hour={0.1: {"rate": 0.01 * math.exp(8 * (scale / rate_from - 1)),
                                                          "method": "tail (generalised Pareto above 5 Hz)"}})
    return evaluate


def test_each_crossing_is_found_within_five_percent_from_the_grids_bracket():
    evaluate = _fake(2.7, 13.0, 1.7)
    grid = [(s, evaluate(s)) for s in (1.0, 2.0, 3.0, 10.0, 30.0)]
    calls = []
    found = find_scales(lambda s: calls.append(s) or evaluate(s), grid, criteria(0.01, [0.1]))
    for name, truth in (("slips_from_scale", 2.7), ("uncontrolled_from_scale", 13.0),
                        ("excursion_limit_from_scale_m0.1", 1.7)):
        got = found[name]
        lo, hi = got["bracket"]
        assert got["state"] == "found" and lo <= truth <= hi, (name, got)
        assert abs(got["scale"] / truth - 1) <= TOLERANCE and hi / lo <= (1 + TOLERANCE) / (1 - TOLERANCE)
    assert found["evaluations"] == len(calls) <= MAX_EVALUATIONS
    assert all(1.0 < s < 30.0 for s in calls)  # only inside the grid's brackets


def test_a_bracket_across_the_rates_change_of_estimate_says_so():
    """The rate's estimate is Rice's below 1.6 (a tiny rate: every realisation stuck) and the tail's from 1.6 on
    (above the limit): the search closes its bracket on that step and says that the estimate changes there, and
    the report's text with it; where one estimate holds across the bracket (the smooth fake, the slip onset) there
    is no such note."""
    from benchfit.operation.whatif import scales_of
    from benchfit.report.operation_text import scale_text

    def evaluate(scale):
        tail = scale >= 1.6
        return SimpleNamespace(scale=scale, slip_fraction=0.01 * (scale / 2.7) ** 3, uncontrolled_fraction=0.0,
                               excursions_per_hour={0.1: {
                                   "rate": (0.5 if tail else 1e-13) * scale,
                                   "method": "tail (generalised Pareto above 5 Hz, 60 passages)" if tail
                                   else "Rice (Gaussian, stuck)"}})

    found = find_scales(evaluate, [(s, evaluate(s)) for s in (1.0, 3.0, 10.0)], criteria(0.01, [0.1]))
    ex = found["excursion_limit_from_scale_m0.1"]
    assert ex["state"] == "found" and ex["bracket"][0] < 1.6 <= ex["bracket"][1]
    assert ex["estimate_switch"] == ["Rice", "tail"]
    assert found["slips_from_scale"]["estimate_switch"] is None
    text = scale_text(scales_of(found, [0.1]), "excursion_limit_from_scale", "0.1")
    assert text.endswith(", where the estimate changes from Rice to tail"), text
    smooth = find_scales(_fake(2.7, 13.0, 1.7), [(s, _fake(2.7, 13.0, 1.7)(s)) for s in (1.0, 3.0, 10.0)],
                         criteria(0.01, [0.1]))
    assert smooth["excursion_limit_from_scale_m0.1"]["estimate_switch"] is None
    assert "estimate" not in scale_text(scales_of(smooth, [0.1]), "excursion_limit_from_scale", "0.1")


def test_below_and_beyond_the_scan_and_an_exhausted_search_say_so():
    evaluate = _fake(0.05, 100.0, 0.5)
    grid = [(s, evaluate(s)) for s in (1.0, 3.0)]
    found = find_scales(evaluate, grid, criteria(0.01, [0.1]))
    # the excursion limit crosses at 0.5: found below the grid (one expansion by 3); the slip onset at 0.05 is below
    # two expansions (1 / 9); lost control beyond the scan
    assert found["excursion_limit_from_scale_m0.1"]["state"] == "found"
    assert found["excursion_limit_from_scale_m0.1"]["scale"] == pytest.approx(0.5, rel=TOLERANCE)
    assert found["slips_from_scale"]["state"] == "below the scan"
    assert found["slips_from_scale"]["bracket"][0] is None and found["slips_from_scale"]["bracket"][1] < 0.2
    assert found["uncontrolled_from_scale"] == {"scale": None, "bracket": [3.0, None], "state": "beyond the scan"}
    import benchfit.operation.scales as sc

    old = sc.MAX_EVALUATIONS
    try:
        sc.MAX_EVALUATIONS = 1
        short = find_scales(_fake(2.7, 13.0, 1.7), [(s, _fake(2.7, 13.0, 1.7)(s)) for s in (1.0, 30.0)],
                            criteria(0.01, [0.1]))
    finally:
        sc.MAX_EVALUATIONS = old
    assert {short[k]["state"] for k in ("slips_from_scale", "uncontrolled_from_scale")} == {"not resolved"}


def test_the_monte_carlos_slip_onset_agrees_with_a_fine_scan(cold):  # noqa: F811
    """The 60 g damper under the test's excitation, 10 s records, 4 realisations: the bisection's slip onset (from the
    grid 1, 3, 10) agrees with a scan in steps of 2 % around it, made with the same seeds."""
    from benchfit.operation.montecarlo import predict_weight

    def evaluate(scale):
        return predict_weight(cold, 60, _mu_n(60), 5.6e-7, 2000.0, 10.0, half_bandwidths_hz={0.1: 9.1}, scale=scale,
                              realisations=4, seed=1)

    grid = [(s, evaluate(s)) for s in (1.0, 3.0, 10.0)]
    found = find_scales(evaluate, grid, {"slips_from_scale": lambda p: p.slip_fraction > 0.01})
    got = found["slips_from_scale"]
    assert got["state"] == "found"
    lo, hi = got["bracket"]
    assert evaluate(lo).slip_fraction <= 0.01 < evaluate(hi).slip_fraction
    scan = [got["scale"] * (0.9 + 0.02 * k) for k in range(11)]
    first = next(s for s in scan if evaluate(s).slip_fraction > 0.01)
    assert abs(first / got["scale"] - 1) <= 2 * TOLERANCE


def test_a_search_reads_the_grid_as_its_evaluations_do_whatever_the_rows_count(cold):  # noqa: F811
    """A grid row's figures for the search are its first two realisations alone, which are what a two-realisation
    evaluation at its scale gives (the same seeds, the same forces); so the scales found from rows of 4 or of 8
    realisations are the same, where the rows' own figures (which the search read before) differ."""
    from benchfit.operation.montecarlo import predict_weight
    from benchfit.operation.scales import REALISATIONS

    def run(scale, n, first=0):
        return predict_weight(cold, 60, _mu_n(60), 5.6e-7, 2000.0, 10.0, half_bandwidths_hz={0.1: 9.1, 0.3: 3.0},
                              scale=scale, realisations=n, seed=1, first_figures=first)

    row, two = run(3.0, 8, REALISATIONS), run(3.0, REALISATIONS)
    seen = row.as_first()
    assert 0 < two.slip_fraction and row.slip_fraction != two.slip_fraction  # the rows' own figure is another
    assert (seen.slip_fraction, seen.uncontrolled_fraction) == (two.slip_fraction, two.uncontrolled_fraction)
    assert seen.excursions_per_hour == two.excursions_per_hour and seen.n_realisations == REALISATIONS
    assert run(3.0, REALISATIONS, REALISATIONS).first is None  # the row is its own first realisations
    tests = criteria(0.01, [0.1, 0.3])
    found = [find_scales(lambda sc: run(sc, REALISATIONS), [(sc, run(sc, n, REALISATIONS).as_first())
                                                            for sc in (1.0, 3.0, 10.0)], tests) for n in (4, 8)]
    assert found[0] == found[1]
    assert found[0]["slips_from_scale"]["state"] == "found"


def test_the_report_writes_each_state_of_a_found_scale():
    from benchfit.report.operation_text import scale_text

    v = {"slips_from_scale": 2.31, "slips_from_scale_bracket": [2.2, 2.43], "slips_from_scale_state": "found",
         "uncontrolled_from_scale": None, "uncontrolled_from_scale_bracket": [5.0, None],
         "uncontrolled_from_scale_state": "beyond the scan",
         "excursion_limit_from_scale": {"0.1": None}, "excursion_limit_from_scale_bracket": {"0.1": [None, 0.33]},
         "excursion_limit_from_scale_state": {"0.1": "below the scan"}}
    assert scale_text(v, "slips_from_scale") == "2.31 (2.2 .. 2.43)"
    assert scale_text(v, "uncontrolled_from_scale") == "beyond the scan (> 5)"
    assert scale_text(v, "excursion_limit_from_scale", "0.1") == "below the scan (< 0.33)"
    assert scale_text({**v, "slips_from_scale_state": "not resolved"}, "slips_from_scale").endswith("not resolved")
    assert scale_text({"slips_from_scale": 3.0}, "slips_from_scale") == "3"  # from the grid
    assert scale_text({"slips_from_scale": None}, "slips_from_scale") == "beyond the scan"


def test_interpolated_steps_close_a_smooth_bracket_sooner_than_halving():
    """On smooth figures (a power law in the scale, as a Monte Carlo's with common random numbers nearly is) the
    interpolated, nudged steps find every crossing within the tolerance in fewer evaluations than halving: a plain
    test (no figure to interpolate) is halved, and the same crossings take more evaluations."""
    evaluate = _fake(2.7, 13.0, 1.7)
    grid = [(s, evaluate(s)) for s in (1.0, 2.0, 3.0, 10.0, 30.0)]
    tests = criteria(0.01, [0.1])
    interpolated = find_scales(evaluate, grid, tests)
    halved = find_scales(evaluate, grid, {k: (lambda p, t=t: t(p)) for k, t in tests.items()})
    for name, truth in (("slips_from_scale", 2.7), ("uncontrolled_from_scale", 13.0),
                        ("excursion_limit_from_scale_m0.1", 1.7)):
        for found in (interpolated, halved):
            lo, hi = found[name]["bracket"]
            assert found[name]["state"] == "found" and lo <= truth <= hi
    assert interpolated["evaluations"] <= 7 < halved["evaluations"], (interpolated["evaluations"],
                                                                      halved["evaluations"])
