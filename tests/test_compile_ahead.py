"""Kernels compiled ahead in a second process: this process then loads them from numba's cache, and a compiling
process that dies leaves nothing waiting."""

import os
import subprocess
import sys
import textwrap

import pytest

from benchfit.simulate import compile_ahead

numba = pytest.importorskip("numba")


def test_ready_returns_at_once_where_nothing_was_started():
    compile_ahead.ready("forced")  # nothing started in this process: returns, whatever the cache holds
    with pytest.raises(ValueError, match="unknown kernel family"):
        compile_ahead.compile_family("quadratic")


def _run(script, tmp_path):
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "numba")}  # an empty cache: a fresh installation
    env.pop("BENCHFIT_PURE_PYTHON", None)
    proc = subprocess.run([sys.executable, "-c", textwrap.dedent(script)], capture_output=True, text=True, env=env,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr
    return proc.stdout


@pytest.mark.long
def test_a_family_compiled_ahead_is_loaded_from_the_cache(tmp_path):
    out = _run("""
        import numpy as np
        from benchfit.simulate import compile_ahead, forced
        print("before", forced.needs_compiling())
        compile_ahead.start(["forced"])
        compile_ahead.ready("forced")
        print("after", forced.needs_compiling())
        r = forced.simulate_forced(0.073, 0.34, 0.0013, 0.006, np.random.default_rng(0).standard_normal(500), 0.05)
        st = forced._kernel.stats
        print("hits", sum(st.cache_hits.values()), "misses", sum(st.cache_misses.values()),
              "finite", bool(np.all(np.isfinite(r.u))))
    """, tmp_path)
    assert "before True" in out and "after False" in out  # compiled by the other process, into the cache
    assert "misses 0" in out and "hits 0" not in out and "finite True" in out  # loaded here, not compiled again


def test_a_compiling_process_that_dies_leaves_nothing_waiting(tmp_path):
    out = _run("""
        import time
        from benchfit.simulate import compile_ahead
        compile_ahead.start(["elastic", "forced2d"])
        compile_ahead._started["process"].kill()
        t0 = time.perf_counter()
        compile_ahead.ready("forced2d")
        print("waited", time.perf_counter() - t0)
    """, tmp_path)
    assert float(out.split()[-1]) < 10.0  # not the compile time of either family: released when the process died
