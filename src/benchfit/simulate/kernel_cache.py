"""Where numba caches the compiled kernels: a folder named by a hash of the simulator's sources.

numba keys a cached kernel by its own source file's time stamp only. A kernel that calls a kernel of another
module (the steady states call ``fast._kernel``, the 2D forced kernel calls ``forced._coeffs``) would load its
stale compiled code, callee included, after only the callee's file changed: an upgrade that rewrites some files, a
``git checkout``, an edit in an editable install. So every kernel is cached under
``<base>/<hash of simulate/*.py>``, and a change to any of them starts a fresh folder. ``<base>`` is
``$NUMBA_CACHE_DIR`` when set, else ``platformdirs.user_cache_dir("benchfit")/kernels``; folders of other sources
untouched for KEEP_DAYS are removed when a new one is made.
"""

import hashlib
import os
import shutil
import time
from pathlib import Path

KEEP_DAYS = 7
_DONE = {}


def source_hash(sources=None):
    """A hash of every simulator source (the .py files of ``sources``, default this folder, by name and content)."""
    h = hashlib.sha256()
    for path in sorted(Path(sources or Path(__file__).resolve().parent).glob("*.py")):
        h.update(path.name.encode())
        h.update(path.read_bytes())
    return h.hexdigest()[:16]


def folder():
    """The cache folder for the sources as they are now (not created)."""
    base = os.environ.get("NUMBA_CACHE_DIR")
    if not base:
        import platformdirs

        base = Path(platformdirs.user_cache_dir("benchfit")) / "kernels"
    return Path(base) / source_hash()


def configure(numba):
    """Point numba's cache at :func:`folder`; before any kernel is decorated (the kernel modules call it on import)."""
    if "dir" in _DONE:
        return _DONE["dir"]
    d = folder()
    try:
        fresh = not d.exists()
        d.mkdir(parents=True, exist_ok=True)
        if fresh:
            _prune(d)
        else:
            os.utime(d)  # in use: not pruned by another version's first run
    except OSError:  # an unwritable cache: numba then compiles in memory, as it would there
        pass
    numba.config.CACHE_DIR = str(d)
    _DONE["dir"] = d
    return d


def _prune(keep):
    """Remove the sibling folders (other sources) nobody has used for KEEP_DAYS (best effort)."""
    cutoff = time.time() - KEEP_DAYS * 86400
    for other in keep.parent.iterdir():
        try:
            if other != keep and other.is_dir() and len(other.name) == 16 and other.stat().st_mtime < cutoff:
                shutil.rmtree(other, ignore_errors=True)
        except OSError:
            pass
