"""An on-disk cache of exact simulator results, keyed by their nondimensional inputs.

The exact responses a fit needs (the master curve, a fixed-frequency drive sweep, a frequency
sweep table) depend only on the nondimensional shape (eps, p, xi1, xi2), the drives q and the
frequencies Omega, never on the bench's units. A rerun of a campaign, another campaign of the same
cavity, and the test suite ask for the same ones again; they are kept as ``.npz`` files in the
user's cache directory (``platformdirs.user_cache_dir("benchfit")/exact``, or
``$BENCHFIT_CACHE_DIR``), keyed by a SHA-256 of the exact inputs (floats by their repr, so a key
never matches a neighbouring input), the solver revision and the benchfit version.

``BENCHFIT_NO_CACHE=1`` turns it off. A file that cannot be read is recomputed; a cache that
cannot be written (a read-only home) is skipped silently: the cache only ever saves time.
"""

import hashlib
import json
import os
import zipfile
from pathlib import Path

import numpy as np

#: bump when the simulator's results change (a new event finder, a different steady-state criterion)
#: 2: the peak search also refines below every drop of the branch (maxima a coarse step straddled)
#: 3: the peak finder's scan starts below Omega = 1 (elastic contacts)
#: 4: the tracker searches the levels from 0.95 to 1.25 * 4/pi (the large-motion peak overtakes the tracked one)
#: 5: the tracker walks down the branch below a tracked peak (a higher hump there hands the level to the search)
#: 6: the tracker follows every hump (folds bisected, new humps found below), no longer searching fold levels
#: 7: the search's refinement continues from the nearest orbit solved (in shorter steps where Newton cannot jump),
#:    brackets with converged neighbours, follows a maximum at the scan's first point down, refines a second hump;
#:    the tracker walks for new humps from 0.13 * 4/pi (0.15)
#: 8: a steady state Newton cannot reach is found by a time march and polished (never left unconverged); the
#:    fixed-frequency and frequency-sweep tables refine their drive grid where interpolation misses the response
#:    (and keep each interval's error estimate)
SOLVER_REVISION = 8


def cache_dir() -> Path:
    env = os.environ.get("BENCHFIT_CACHE_DIR")
    if env:
        return Path(env)
    import platformdirs

    return Path(platformdirs.user_cache_dir("benchfit")) / "exact"


def enabled() -> bool:
    return os.environ.get("BENCHFIT_NO_CACHE", "").strip().lower() not in ("1", "true", "yes")


def key(kind, inputs) -> str:
    """The cache key of a computation: its kind and exact inputs (numbers, lists, arrays, strings)."""
    from benchfit import __version__

    def plain(x):
        if isinstance(x, np.ndarray):
            return [plain(v) for v in x.tolist()]
        if isinstance(x, (list, tuple)):
            return [plain(v) for v in x]
        if isinstance(x, (np.floating, float)):
            return repr(float(x))
        if isinstance(x, (np.integer, int)):
            return int(x)
        return x

    doc = {"kind": kind, "inputs": {k: plain(v) for k, v in sorted(inputs.items())},
           "solver": SOLVER_REVISION, "benchfit": __version__}
    return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()


def _path(kind, inputs):
    return cache_dir() / f"{kind}-{key(kind, inputs)[:32]}.npz"


def load(path):
    """The arrays stored at ``path``, or None when it is missing or cannot be read."""
    try:
        with np.load(path, allow_pickle=False) as f:
            return {k: f[k] for k in f.files}
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):
        return None


def store(path, arrays):
    """Write ``arrays`` (name -> array) at ``path`` atomically (a reader never sees half a file); skipped silently
    where the folder cannot be written."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f"{path.stem}.{os.getpid()}.part.npz")
        np.savez(tmp, **arrays)
        os.replace(tmp, path)
    except OSError:
        pass


def lookup(kind, inputs):
    """The stored result of a computation with these inputs, or None (also when the cache is off)."""
    if not enabled():
        return None
    return load(_path(kind, inputs))


def cached(kind, inputs, compute):
    """``compute()`` (a dict of arrays), or its result from an earlier call with the same inputs."""
    if not enabled():
        return {k: np.asarray(v) for k, v in compute().items()}
    found = lookup(kind, inputs)
    if found is not None:
        return found
    out = {k: np.asarray(v) for k, v in compute().items()}
    store(_path(kind, inputs), out)
    return out
