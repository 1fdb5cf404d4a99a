"""A progress bar for long loops (tqdm on stderr), silent when asked or when stderr is not a terminal."""

import sys

#: loops shorter than this show no bar
MIN_ITEMS = 8


def progress(items, what, quiet=False):
    """``items``, wrapped in a tqdm bar on stderr for long loops (``quiet`` or a non-terminal: no bar)."""
    items = list(items)
    if quiet or len(items) < MIN_ITEMS or not sys.stderr.isatty():
        return items
    from tqdm import tqdm

    return tqdm(items, desc=what, unit=what.rstrip("s") if what.endswith("s") else what, file=sys.stderr,
                leave=False)


def progress_callback(what, quiet=False):
    """A callable(done, total) that drives one tqdm bar on stderr, or None when quiet or not a terminal."""
    if quiet or not sys.stderr.isatty():
        return None
    from tqdm import tqdm

    bar = {}

    def update(done, total):
        if "bar" not in bar:
            bar["bar"] = tqdm(total=total, desc=what, file=sys.stderr, leave=False)
        bar["bar"].n = done
        bar["bar"].refresh()
        if done >= total:
            bar["bar"].close()

    return update
