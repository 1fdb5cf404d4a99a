"""The compiled kernels are cached per version of the simulator's sources: numba itself keys a kernel by its own
file only, so a kernel whose callee in another module changed would load stale code."""

import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import benchfit.simulate
from benchfit.simulate import kernel_cache


def test_the_hash_follows_every_kernel_source_and_no_other(tmp_path):
    src = Path(benchfit.simulate.__file__).parent
    for f in src.glob("*.py"):
        shutil.copy(f, tmp_path / f.name)
    assert kernel_cache.source_hash(tmp_path) == kernel_cache.source_hash()
    names = [n for n, _ in kernel_cache.kernel_sources(tmp_path)]
    # the modules that define kernels, and what they import: the constants of trajectory.py are frozen into them
    assert {"simulate/fast.py", "simulate/forced2d.py", "simulate/jenkins.py", "simulate/trajectory.py"} <= set(names)
    # the pure-Python ones, which no kernel reaches
    assert not {"simulate/tracking.py", "simulate/sweep.py", "simulate/cache.py"} & set(names)

    def edited(name):
        f = tmp_path / name
        before = f.read_text()
        f.write_text(before + "\n# an edit\n")
        changed = kernel_cache.source_hash(tmp_path) != kernel_cache.source_hash()
        f.write_text(before)
        return changed

    assert edited("fast.py")  # a callee of the steady-state and elastic kernels, in its own file
    assert edited("trajectory.py")
    assert not edited("tracking.py") and not edited("sweep.py")
    # a new module with kernels counts from the start
    (tmp_path / "newkernel.py").write_text("import numba\n")
    assert "simulate/newkernel.py" in [n for n, _ in kernel_cache.kernel_sources(tmp_path)]


def test_numba_caches_under_the_given_folder_and_the_sources_hash(tmp_path):
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path)}
    out = subprocess.run([sys.executable, "-c", "import numba, benchfit.simulate.forced as f; "
                          "print(numba.config.CACHE_DIR); print(f._kernel._cache._cache_path)"],
                         capture_output=True, text=True, env=env, check=True).stdout.split()
    want = str(tmp_path / kernel_cache.source_hash())
    assert out[0] == want and out[1].startswith(want)


def test_folders_of_other_sources_unused_for_a_week_are_pruned(tmp_path):
    keep = tmp_path / ("a" * 16)
    recent, old, other = tmp_path / ("b" * 16), tmp_path / ("c" * 16), tmp_path / "not-a-kernel-folder"
    for d in (keep, recent, old, other):
        d.mkdir()
    stale = time.time() - (kernel_cache.KEEP_DAYS + 1) * 86400
    os.utime(old, (stale, stale))
    os.utime(other, (stale, stale))
    kernel_cache._prune(keep)
    assert keep.is_dir() and recent.is_dir() and other.is_dir() and not old.exists()
