"""The master curve: the peak over frequency at each drive level (the bench's resonance-tracking reading), searched
at every level afresh on every CPU (:func:`benchfit.simulate.sweep.peak_over_frequency`) or followed from level to
level (:mod:`benchfit.simulate.tracking`)."""

import sys
from concurrent.futures import as_completed

from benchfit.pools import process_pool
from benchfit.simulate import sweep


def _peak_task(args):
    eps, p, xi1, xi2, q, kw = args
    return sweep.peak_over_frequency(eps, p, xi1, xi2, q, **kw)


def master_curve(eps, p, xi1, xi2, qs, *, workers=None, progress=None, method="search", **kw):
    """Peak over frequency at each drive in ``qs``, using all CPU cores.

    ``workers``: process count (default: the CPUs available; 1 runs in this process).
    ``progress``: True for a progress bar on stderr, a callable(done, total), or None
    (a bar only when stderr is a terminal).
    ``method``: "search" searches every level afresh (the reference); "track" follows the peak
    from level to level in one process (:mod:`benchfit.simulate.tracking`, about 6 times fewer
    steady states on the paper's curve), searching where it cannot track.
    """
    if method == "track":
        from benchfit.simulate.tracking import track_master_curve

        return track_master_curve(eps, p, xi1, xi2, qs, **{k: v for k, v in kw.items()
                                                           if k in ("omega_tol", "tol", "kappa_contact")})
    if method != "search":
        raise ValueError(f"method must be 'search' or 'track', got {method!r}")
    qs = [float(q) for q in qs]
    tasks = [(eps, p, xi1, xi2, q, kw) for q in qs]
    report = _progress_callback(progress, len(tasks))
    if workers is None:
        from benchfit.cpus import available_cpus

        workers = available_cpus()
    if workers <= 1 or len(tasks) == 1:
        out = []
        for k, t in enumerate(tasks):
            out.append(_peak_task(t))
            report(k + 1)
        return out
    out = [None] * len(tasks)
    with process_pool(workers) as pool:
        futures = {pool.submit(_peak_task, t): k for k, t in enumerate(tasks)}
        for done, fut in enumerate(as_completed(futures), start=1):
            out[futures[fut]] = fut.result()
            report(done)
    return out


def _progress_callback(progress, total):
    if callable(progress):
        return lambda done: progress(done, total)
    show = progress if progress is not None else sys.stderr.isatty()
    if not show:
        return lambda done: None

    def bar(done):
        width = 30
        filled = int(width * done / total)
        sys.stderr.write(f"\r  master curve [{'#' * filled}{'.' * (width - filled)}] {done}/{total}")
        if done == total:
            sys.stderr.write("\n")
        sys.stderr.flush()

    return bar
