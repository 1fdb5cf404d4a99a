"""Where numba caches the compiled kernels: a folder named by a hash of the simulator's sources.

numba keys a cached kernel by its own source file's time stamp only. A kernel that calls a kernel of another
module (the steady states call ``fast._kernel``, the 2D forced kernel calls ``forced._coeffs``) would load its
stale compiled code, callee included, after only the callee's file changed: an upgrade that rewrites some files, a
``git checkout``, an edit in an editable install. So every kernel is cached under
``<base>/<hash of the kernels' sources>`` (:func:`kernel_sources`: the modules that use numba and every module they
import), and a change to any of them starts a fresh folder. ``<base>`` is
``$NUMBA_CACHE_DIR`` when set, else ``platformdirs.user_cache_dir("benchfit")/kernels``; folders of other sources
untouched for KEEP_DAYS are removed when a new one is made.
"""

import ast
import hashlib
import os
import shutil
import time
from pathlib import Path

KEEP_DAYS = 7
_DONE = {}


def _module_imports(tree):
    """The import statements that bind a module's globals: those outside any function (a kernel can only reach
    module globals, and numba compiles no import)."""
    stack = list(tree.body)
    while stack:
        node = stack.pop()
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
            continue
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            yield node
        else:
            stack.extend(ast.iter_child_nodes(node))


def _compiles(imports):
    """Whether a module defines kernels: it imports numba, or a benchfit module's njit decorator."""
    for node in imports:
        if isinstance(node, ast.Import) and any(a.name.split(".")[0] == "numba" for a in node.names):
            return True
        if isinstance(node, ast.ImportFrom) and ((node.module or "").split(".")[0] == "numba"
                                                 or any("njit" in a.name or a.name == "numba" for a in node.names)):
            return True
    return False


def kernel_sources(sources=None):
    """The files a compiled kernel can hold code or constants of: every module of ``sources`` (default this folder)
    that defines kernels, and every benchfit module they import at module level, transitively. numba takes a kernel's
    callees and frozen globals from its module's namespace, which only those imports fill. The simulator's
    pure-Python modules (the peak search and tracking, the steady-state wrappers, the disk cache) are not among them,
    so editing one compiles nothing again. Returns (name relative to the package, path) pairs, sorted."""
    root = Path(sources or Path(__file__).resolve().parent)
    package = Path(__file__).resolve().parents[1]  # benchfit/, for the modules outside the simulator

    def resolve(module):
        parts = module.split(".")[1:]  # without "benchfit"
        base, rel = (root, parts[1:]) if parts[:1] == ["simulate"] else (package, parts)
        for path in ((base.joinpath(*rel).with_suffix(".py"),) if rel else ()) + (base.joinpath(*rel, "__init__.py"),):
            if path.is_file():
                return path
        return None

    def imports(path):
        return list(_module_imports(ast.parse(path.read_text(encoding="utf-8"))))

    todo = [p for p in root.glob("*.py") if _compiles(imports(p))]
    seen = set()
    while todo:
        path = todo.pop()
        if path in seen:
            continue
        seen.add(path)
        for node in imports(path):
            if isinstance(node, ast.ImportFrom) and node.level == 0 and (node.module or "").startswith("benchfit"):
                # the submodules named in the import, else the module the names come from
                subs = [m for m in (resolve(f"{node.module}.{a.name}") for a in node.names) if m is not None]
                found = subs if len(subs) == len(node.names) else [*subs, resolve(node.module)]
            elif isinstance(node, ast.Import):
                found = [resolve(a.name) for a in node.names if a.name.startswith("benchfit.")]
            else:
                continue
            todo.extend(m for m in found if m is not None and m not in seen)
    names = {p: (f"simulate/{p.name}" if p.parent == root else p.relative_to(package).as_posix()) for p in seen}
    return sorted((names[p], p) for p in seen)


def source_hash(sources=None):
    """A hash of the kernels' sources (:func:`kernel_sources`, by name and content)."""
    h = hashlib.sha256()
    for name, path in kernel_sources(sources):
        h.update(name.encode())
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
