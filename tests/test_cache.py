"""The on-disk cache of exact simulator results: same answers as a direct solve, never a stale or
neighbouring one, and never in the way (corrupt files recomputed, an unwritable cache skipped)."""

import numpy as np
import pytest

from benchfit.simulate import cache


@pytest.fixture
def tmp_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("BENCHFIT_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.delenv("BENCHFIT_NO_CACHE", raising=False)
    return tmp_path / "cache"


def _counting(value):
    calls = []

    def compute():
        calls.append(1)
        return {"amplitude": np.array(value, float)}

    return compute, calls


def test_second_call_reads_the_file_and_returns_the_same_arrays(tmp_cache):
    compute, calls = _counting([1.0, 2.5, np.nan])
    a = cache.cached("master_curve", {"shape": (0.073, 0.34, 0.0013, 0.006), "q": np.geomspace(1e-3, 1, 5)}, compute)
    b = cache.cached("master_curve", {"shape": (0.073, 0.34, 0.0013, 0.006), "q": np.geomspace(1e-3, 1, 5)}, compute)
    assert len(calls) == 1
    np.testing.assert_array_equal(a["amplitude"], b["amplitude"])
    assert len(list(tmp_cache.glob("master_curve-*.npz"))) == 1


def test_a_neighbouring_input_is_another_key():
    base = {"shape": (0.073, 0.34, 0.0013, 0.006), "q": [0.1, 0.2], "direction": "up"}
    k = cache.key("fixed_frequency", base)
    assert cache.key("fixed_frequency", {**base, "shape": (0.073, 0.34, 0.0013, 0.006 + 1e-16)}) != k
    assert cache.key("fixed_frequency", {**base, "direction": "down"}) != k
    assert cache.key("frequency_sweep", base) != k
    assert cache.key("fixed_frequency", dict(base)) == k


def test_a_corrupt_file_is_recomputed(tmp_cache):
    compute, calls = _counting([3.0])
    inputs = {"q": [1.0]}
    cache.cached("master_curve", inputs, compute)
    [path] = tmp_cache.glob("*.npz")
    path.write_bytes(b"not an npz file")
    out = cache.cached("master_curve", inputs, compute)
    assert len(calls) == 2 and out["amplitude"].tolist() == [3.0]


def test_disabled_and_unwritable_caches_compute_every_time(tmp_path, monkeypatch):
    compute, calls = _counting([1.0])
    monkeypatch.setenv("BENCHFIT_NO_CACHE", "1")
    cache.cached("master_curve", {"q": [1.0]}, compute)
    cache.cached("master_curve", {"q": [1.0]}, compute)
    assert len(calls) == 2
    monkeypatch.delenv("BENCHFIT_NO_CACHE")
    blocker = tmp_path / "file"
    blocker.write_text("a file where the cache folder would go")
    monkeypatch.setenv("BENCHFIT_CACHE_DIR", str(blocker / "cache"))
    assert cache.cached("master_curve", {"q": [1.0]}, compute)["amplitude"].tolist() == [1.0]
    assert len(calls) == 3


def test_exact_fit_with_and_without_the_cache_agree(tmp_cache, monkeypatch):
    """The cached exact responses are the direct solves: the fit is the same to rounding (the exact fit with
    the shape held: one master curve per fit, the same cache path as the full-shape fit's five)."""
    from benchfit.fits.analytic_fit import _fit_analytic
    from benchfit.fits.damper_data import _analytic_view
    from benchfit.fits.exact_fit import refit_exact
    from tests.campaigns import campaign

    data = campaign(3)
    analytic = _fit_analytic(_analytic_view(data), True)

    def exact():
        return refit_exact(data, analytic, workers=1, shape="held")

    cold = exact()  # fills the cache
    warm = exact()  # reads it
    monkeypatch.setenv("BENCHFIT_NO_CACHE", "1")
    direct = exact()
    for f in (warm, direct):
        np.testing.assert_allclose(f.free.extra["d_w_hz"], cold.free.extra["d_w_hz"], rtol=1e-12)
    assert list(tmp_cache.glob("master_curve-*.npz"))
