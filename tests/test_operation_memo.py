"""The what-if's results kept on disk (operation/memo.py): a stored result is the computed one, bit for bit; a rerun
computes nothing it has; any change of an input or of the code computes afresh; a damaged file is recomputed."""

import json
import math

import numpy as np
import pytest

from benchfit.operation import memo
from benchfit.operation.montecarlo import Prediction, predict_weight
from tests.test_operation_mc import _mu_n, cold_system


def _same_prediction(a, b):
    for name in Prediction.__dataclass_fields__:
        x, y = getattr(a, name), getattr(b, name)
        if name == "detunings":
            assert (x is None) == (y is None)
            if x is not None:
                assert len(x) == len(y) and all(np.array_equal(p, q) for p, q in zip(x, y, strict=True))
        elif isinstance(x, float) and math.isnan(x):
            assert math.isnan(y), name
        else:
            assert x == y and type(x) is type(y), name


def test_a_stored_prediction_is_the_computed_one():
    """Every field round-trips exactly: the margins' float keys, the intervals' tuples, the histogram, the first
    realisations' figures, the kept detuning records, an infinite variance reduction (a damper that never slipped)."""
    cold = cold_system()
    edges = np.linspace(-20, 20, 31)
    slipping = predict_weight(cold, 45, _mu_n(45), 5.6e-7, 1000.0, 10, half_bandwidths_hz={0.1: 9.1, 0.3: 6.5},
                              scale=3.0, realisations=3, seed=2, hist_edges_hz=edges, keep_detunings=2,
                              first_figures=2)
    stuck = predict_weight(cold, 120, _mu_n(120), 5.6e-7, 1000.0, 10, half_bandwidths_hz={0.1: 9.1},
                           realisations=3, seed=2)
    assert slipping.slip_fraction > 0 and slipping.first is not None and len(slipping.detunings) == 2
    assert math.isinf(stuck.variance_reduction)
    for p in (slipping, stuck):
        doc, arrays = p.to_stored()
        back = Prediction.from_stored(json.loads(json.dumps(doc)), arrays)
        _same_prediction(p, back)
        assert back.to_row() == p.to_row()


def test_keys_change_with_every_input_and_with_the_code(monkeypatch):
    base = {"scale": 1.0, "half": {0.1: 9.1}, "edges": np.arange(3.0), "seed": 1}
    k = memo.key("k", base)
    assert memo.key("k", dict(base)) == k
    for change in ({"scale": 1.0 + 1e-15}, {"half": {0.3: 9.1}}, {"edges": np.arange(3.0) + 1e-12}, {"seed": 2},
                   {"extra": None}):
        assert memo.key("k", {**base, **change}) != k, change
    assert memo.key("other", base) != k
    other = {**memo._platform(), "numpy": "another numpy"}
    monkeypatch.setattr(memo, "_platform", lambda: other)
    assert memo.key("k", base) != k
    monkeypatch.undo()
    assert memo.key("k", base) == k
    monkeypatch.setattr(memo, "code_fingerprint", lambda: "another revision of benchfit")
    assert memo.key("k", base) != k


def test_a_rerun_computes_nothing_it_has_and_a_damaged_file_is_recomputed(tmp_path, monkeypatch):
    monkeypatch.setenv("BENCHFIT_CACHE_DIR", str(tmp_path))
    calls = []

    def compute():
        calls.append(1)
        return {"value": 0.1 + 0.2, "when": (1, 2.5), "by": {0.1: [math.inf, None]}}

    codec = (lambda r: (memo.encode(r), {}), lambda d, _a: memo.decode(d))
    first, hit = memo.cached_doc("t", {"x": 1.0}, compute, *codec)
    assert not hit and len(calls) == 1
    again, hit = memo.cached_doc("t", {"x": 1.0}, compute, *codec)
    assert hit and len(calls) == 1 and again == first and type(again["when"]) is tuple
    [path] = tmp_path.glob("t-*.npz")
    path.write_bytes(b"not a zip file")
    third, hit = memo.cached_doc("t", {"x": 1.0}, compute, *codec)
    assert not hit and len(calls) == 2 and third == first
    for off in ("1", "operation"):
        monkeypatch.setenv("BENCHFIT_NO_CACHE", off)
        assert memo.cached_doc("t", {"x": 1.0}, compute, *codec) == (first, False)
    assert len(calls) == 4


def test_the_cache_keeps_below_its_size_the_results_used_last(tmp_path, monkeypatch):
    """Past BENCHFIT_CACHE_MAX_MB the results used longest ago go first (a hit counts as a use), down to 80 % of
    it; the exact responses beside them stay."""
    import os

    monkeypatch.setenv("BENCHFIT_CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(memo, "PRUNE_EVERY", 1)
    codec = (lambda r: (memo.encode(None), {"a": r}), lambda _d, a: a["a"])
    (tmp_path / "master_curve-x.npz").write_bytes(b"\0" * 50_000)
    for k in range(5):
        memo.cached_doc("operation-t", {"k": k}, lambda: np.zeros(10_000), *codec)  # 80 kB each
    paths = {k: memo._path("operation-t", {"k": k}) for k in range(5)}
    for k, p in paths.items():
        os.utime(p, (1e9 + k, 1e9 + k))  # stored in order 0..4
    assert memo.cached_doc("operation-t", {"k": 0}, lambda: np.ones(1), *codec)[1]  # a hit: 0 is now the newest
    monkeypatch.setenv("BENCHFIT_CACHE_MAX_MB", "0.35")
    memo.prune()
    kept = sorted(k for k, p in paths.items() if p.exists())
    assert kept == [0, 3, 4]  # 5 x 80 kB over 350 kB: down to 280 kB, the oldest first (1 and 2)
    assert (tmp_path / "master_curve-x.npz").exists()
    monkeypatch.setenv("BENCHFIT_CACHE_MAX_MB", "not a number")
    assert memo.max_bytes() == memo.MAX_MB * 1e6


def test_the_what_if_from_the_cache_is_the_computed_one(tmp_path, monkeypatch):
    """operate() twice on the example's fit: the second run simulates nothing (every Monte Carlo job and RF loop
    assessment is read back) and gives the same document, bit for bit."""
    from benchfit.operation import whatif

    monkeypatch.setenv("BENCHFIT_CACHE_DIR", str(tmp_path))
    plan, records = _small_plan(tmp_path)
    first = whatif.gather(plan, [whatif.operate_records(plan, records, workers=1)])
    assert len(first.row_records) == 4 and first.loop and first.margins["cav2"]["45"]["evaluations"] > 0
    assert any(tmp_path.glob("operation-mc-*.npz")) and any(tmp_path.glob("operation-loop-assess-*.npz"))

    def refuse(*_a, **_k):
        raise AssertionError("computed again")

    monkeypatch.setattr(whatif, "_compute", refuse)
    import benchfit.rfloop.need as need

    monkeypatch.setattr(need, "assess", refuse)
    monkeypatch.setattr(need, "best_loaded_q", refuse)
    second = whatif.gather(plan, [whatif.operate_records(plan, records, workers=1)])
    assert json.dumps(second.to_dict(), sort_keys=True) == json.dumps(first.to_dict(), sort_keys=True)


def _small_plan(folder):
    """The example's (rigid) fit with one short record, two weights, scales 1 and 2, the scales searched and the
    RF loop (seconds to run)."""
    import benchfit
    from benchfit.results import CampaignResult
    from benchfit.stages import steps
    from benchfit.stages.online import analyses_of, record_series
    from tests.conftest import _copy_example

    c = benchfit.load_campaign(_copy_example(folder, operation=True, loop=True))
    res = CampaignResult(config=c.config, tables=c.tables, workers=1)
    steps.compute_analysis(res)
    steps.compute_microphonics(res)
    from benchfit.operation.whatif import plan_operation

    plan = plan_operation(c.config, res.fit, res.constants, res.damper_off, [45.0], [1.0], realisations=2,
                          dims=(1,), loop=steps.loop_of(c.config, {**c.config.settings["rf"], "realisations": 1}))
    recs = record_series(c.config, c.tables, res.fit, res.damper_off, ["cav2"], analysed=analyses_of(res.microphonics))
    name, det, fs, ra = recs[0]
    return plan, [(name, det[: int(20 * fs)], fs, ra)]


@pytest.fixture(autouse=True)
def _fresh_fingerprint():
    yield
    memo.code_fingerprint.cache_clear()
