"""Whether a kernel family is compiled yet, for the kernels to ask before their first run: the state
:mod:`benchfit.simulate.compile_ahead` keeps of the process it started, below the kernels (they import this, it
imports them)."""

import os

#: the compiling process this one started: its pid, one threading.Event per family, the process
_started = {"pid": None, "events": {}, "process": None}


def ready(family):
    """Wait until ``family`` is compiled in the process :func:`benchfit.simulate.compile_ahead.start` launched
    (only in the process that started it)."""
    if _started["pid"] != os.getpid():
        return
    event = _started["events"].get(family)
    if event is not None:
        event.wait()
