"""The what-if's computations kept on disk, so that a rerun does not repeat minutes of Monte Carlo and RF loop.

Each Monte Carlo job (one record, weight, scale and dimension, or one scale search's evaluation) and each RF loop
assessment is a deterministic function of its inputs: the seeded forces, the cold system, the precision. Its
result is kept in the exact-response cache's folder (:mod:`benchfit.simulate.cache`: the user's cache directory,
or ``$BENCHFIT_CACHE_DIR``; ``BENCHFIT_NO_CACHE=1`` turns it off, ``BENCHFIT_NO_CACHE=operation`` this part
alone), keyed by a SHA-256 of every input (floats by their repr, arrays by the SHA-256 of their bytes), of
benchfit's own source code, and of the interpreter's and numpy's, scipy's and numba's versions: any change to the
code, not only to the simulators, makes a new key, so a stored result is always what this code computes from
these inputs. A rerun of an unchanged campaign (``benchfit run --force``), a campaign with one more weight or
record, or a report changed, computes only what is new. A file that cannot be read is recomputed.

Results are stored as JSON (numbers exactly, by repr) beside their arrays (the detuning records the RF loop runs
on), so a stored result is the computed one bit for bit (tests/test_operation_memo.py).
"""

import dataclasses
import functools
import hashlib
import json
import os
from pathlib import Path

import numpy as np

from benchfit.simulate import cache

#: what each cached kind holds; bump it when the stored layout changes
LAYOUT = 1
#: the what-if's part of the cache is kept below this many megabytes (``$BENCHFIT_CACHE_MAX_MB``), the results
#: used longest ago removed first
MAX_MB = 2000.0
#: the folder's size is checked at a process's first store and every PRUNE_EVERY stores after it
PRUNE_EVERY = 25
_stores = 0


@functools.lru_cache(maxsize=1)
def code_fingerprint():
    """A SHA-256 of every source file of the installed benchfit package (their paths and bytes)."""
    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    for f in sorted(root.rglob("*.py")):
        h.update(str(f.relative_to(root)).encode())
        h.update(b"\0")
        h.update(f.read_bytes())
        h.update(b"\0")
    return h.hexdigest()


def _plain(x):
    """Inputs as JSON: dataclasses by their fields, dicts as (key, value) pairs (keys keep their type), arrays by
    their bytes' SHA-256, shape and dtype, floats exactly."""
    if dataclasses.is_dataclass(x) and not isinstance(x, type):
        return {"dataclass": type(x).__name__, "fields": [[f.name, _plain(getattr(x, f.name))]
                                                           for f in dataclasses.fields(x)]}
    if isinstance(x, np.ndarray):
        a = np.ascontiguousarray(x)
        return {"array": hashlib.sha256(a.tobytes()).hexdigest(), "shape": list(a.shape), "dtype": str(a.dtype)}
    if isinstance(x, dict):
        return {"items": [[_plain(k), _plain(v)] for k, v in sorted(x.items(), key=lambda kv: repr(kv[0]))]}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (np.integer, int)):
        return int(x)
    if isinstance(x, (np.floating, float)):
        return {"float": repr(float(x))}
    if x is None or isinstance(x, str):
        return x
    raise TypeError(f"cannot key a {type(x).__name__}")


@functools.lru_cache(maxsize=1)
def _platform():
    """The interpreter and the numerical libraries, whose last bits a result may depend on."""
    import platform

    import scipy

    try:
        import numba
    except ImportError:  # pragma: no cover
        numba = None
    return {"python": platform.python_version(), "numpy": np.__version__, "scipy": scipy.__version__,
            "numba": getattr(numba, "__version__", None)}


def key(kind, inputs):
    doc = {"kind": kind, "inputs": _plain(inputs), "layout": LAYOUT, "code": code_fingerprint(),
           "platform": _platform()}
    return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()


def _path(kind, inputs):
    return cache.cache_dir() / f"{kind}-{key(kind, inputs)[:32]}.npz"


def encode(x):
    """A result as JSON-able data that :func:`decode` turns back into an equal value: dicts keep their keys'
    types, tuples stay tuples, numpy scalars become Python numbers (non-finite floats as JSON's Infinity/NaN)."""
    if isinstance(x, dict):
        return {"__items__": [[encode(k), encode(v)] for k, v in x.items()]}
    if isinstance(x, tuple):
        return {"__tuple__": [encode(v) for v in x]}
    if isinstance(x, list):
        return [encode(v) for v in x]
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (np.floating,)):
        return float(x)
    if x is None or isinstance(x, (str, int, float)):
        return x
    raise TypeError(f"cannot store a {type(x).__name__}")


def decode(x):
    if isinstance(x, dict):
        if "__tuple__" in x:
            return tuple(decode(v) for v in x["__tuple__"])
        return {decode(k): decode(v) for k, v in x["__items__"]}
    if isinstance(x, list):
        return [decode(v) for v in x]
    return x


def enabled():
    """Whether the what-if's results are kept: the exact cache is on, and ``BENCHFIT_NO_CACHE`` is not
    ``operation`` (which turns off only this one, as the benchmarks do to time the computation itself)."""
    return cache.enabled() and os.environ.get("BENCHFIT_NO_CACHE", "").strip().lower() != "operation"


def cached_doc(kind, inputs, compute, to_stored, from_stored):
    """``compute()``, or its stored result: ``to_stored(result)`` -> (JSON-able document, {name: array}),
    ``from_stored(document, arrays)`` -> the result. Returns (result, whether it came from the cache)."""
    if not enabled():
        return compute(), False
    path = _path(kind, inputs)
    found = cache.load(path)
    if found is not None and "doc" in found:
        try:
            doc = json.loads(str(found.pop("doc")))
            result = from_stored(doc, found)
        except (ValueError, KeyError, TypeError):
            pass  # unreadable: recomputed below
        else:
            try:
                os.utime(path)  # used now: the last to be removed when the folder is pruned
            except OSError:
                pass
            return result, True
    out = compute()
    doc, arrays = to_stored(out)
    cache.store(path, {"doc": np.asarray(json.dumps(doc)), **arrays})
    global _stores
    if _stores % PRUNE_EVERY == 0:
        prune()
    _stores += 1
    return out, False


def max_bytes():
    text = os.environ.get("BENCHFIT_CACHE_MAX_MB", "").strip()
    try:
        mb = float(text) if text else MAX_MB
    except ValueError:
        mb = MAX_MB  # a cache setting never stops a run
    return max(mb, 0.0) * 1e6


def prune():
    """Remove the what-if's stored results used longest ago until they take at most 80 % of :func:`max_bytes`
    (once they exceed it); the exact responses beside them are left alone. Files another process removes or
    writes meanwhile are skipped."""
    files = []
    for f in cache.cache_dir().glob("operation-*.npz"):
        if ".part." in f.name:
            continue  # being written
        try:
            st = f.stat()
        except OSError:
            continue
        files.append((st.st_mtime, st.st_size, f))
    total, limit = sum(size for _, size, _ in files), max_bytes()
    if total <= limit:
        return
    for _, size, f in sorted(files, key=lambda t: (t[0], t[2].name)):
        if total <= 0.8 * limit:
            break
        try:
            f.unlink()
        except OSError:
            continue
        total -= size
