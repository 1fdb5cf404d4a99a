"""Compiling the simulator's kernels ahead, in a second process, while this one works (the first run after installing).

numba compiles a kernel at its first call and caches it on disk. A fresh installation has no cache, and compiling
every kernel a campaign uses takes about half a minute on one core, one family after the other as the run reaches
them. With a second CPU to spare, :func:`start` compiles the families this process will need later in a spawned
process, which writes them to numba's cache, while this process compiles the one it needs first and works on.
:func:`ready`, called before a family's first use, waits until that family is in the cache, so that this process
loads it instead of compiling it a second time.

In any other process (a worker of this one), when nothing was started, or once the family is there, ready() returns
at once. If the compiling process fails or dies, every family counts as ready and this process compiles what it
needs itself, as it would have without it.
"""

import os
import threading

import numpy as np

from benchfit.simulate.kernel_ready import _started, ready  # noqa: F401 (ready: the callers' entry)

#: the kernel families, in the order a campaign reaches them
FAMILIES = ("rigid", "elastic", "forced", "forced2d", "elastic2d")
_SHAPE = (0.073, 0.34, 0.0013, 0.006)


def compile_family(family):
    """Compile (or load from numba's cache) one family by running it on a small problem."""
    if family == "rigid":
        from benchfit.simulate.sweep import peak_over_frequency

        peak_over_frequency(*_SHAPE, 0.3)
    elif family == "elastic":
        from benchfit.simulate.sweep import peak_over_frequency

        peak_over_frequency(*_SHAPE, 0.3, kappa_contact=5.0)
    elif family == "forced":
        from benchfit.simulate.forced import simulate_forced

        simulate_forced(*_SHAPE, np.random.default_rng(0).standard_normal(200), 0.05)
    elif family == "forced2d":
        from benchfit.simulate.forced2d import simulate_forced_2d

        simulate_forced_2d(*_SHAPE, np.random.default_rng(0).standard_normal((200, 2)), 0.05)
    elif family == "elastic2d":
        from benchfit.simulate.jenkins2d import simulate_elastic_2d

        simulate_elastic_2d(*_SHAPE, 5.0, np.random.default_rng(0).standard_normal((200, 2)), 0.05)
    else:
        raise ValueError(f"unknown kernel family {family!r}; expected one of {FAMILIES}")


def _child(families, conn):
    for family in families:
        try:
            compile_family(family)
        except Exception:  # noqa: BLE001 - the parent compiles it itself then
            pass
        conn.send(family)
    conn.close()


def start(families):
    """Compile ``families`` (in this order) in a spawned process; returns at once. At most one per process."""
    families = [f for f in families if f in FAMILIES]
    if not families or _started["pid"] == os.getpid():
        return False
    import multiprocessing as mp

    ctx = mp.get_context("spawn")  # a fresh interpreter: nothing of this process's state (numba, threads) is shared
    receive, send = ctx.Pipe(duplex=False)
    proc = ctx.Process(target=_child, args=(families, send), daemon=True, name="benchfit-compile-ahead")
    proc.start()
    send.close()
    events = {f: threading.Event() for f in families}

    def listen():
        try:
            while True:
                events[receive.recv()].set()
        except (EOFError, OSError, KeyError):
            pass
        for e in events.values():  # done, or the compiling process died: nothing more to wait for
            e.set()

    threading.Thread(target=listen, daemon=True, name="benchfit-compile-ahead").start()
    _started.update(pid=os.getpid(), events=events, process=proc)
    return True
