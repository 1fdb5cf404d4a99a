"""Process pools whose workers never outlive the command that started them.

Every pool of benchfit (master curves, contact curves, shape tables, the operation Monte Carlo, the report's
figures) is made by :func:`process_pool`:

- on an error, Ctrl-C or SIGTERM in the parent the pool is stopped, not waited for: queued jobs are cancelled
  and the workers terminated (``ProcessPoolExecutor``'s own exit waits for the running jobs, which for a
  simulation that does not end meant a parent deaf to SIGTERM);
- each worker asks the kernel to kill it when its parent dies (Linux ``PR_SET_PDEATHSIG``), so that a parent
  killed by SIGKILL does not leave its workers blocked on a pipe forever;
- a worker takes SIGTERM's default action and ignores SIGINT (a terminal's Ctrl-C reaches the whole process
  group; the parent handles it and stops the pool);
- the workers are forked at once, with SIGTERM, SIGHUP and SIGINT held back meanwhile: a signal handled while
  Python runs its fork hooks is reported as "ignored" and lost (a SIGTERM then let a survey run to its end).
"""

import ctypes
import os
import signal
import sys
from concurrent.futures import ProcessPoolExecutor
from contextlib import contextmanager

_PR_SET_PDEATHSIG = 1
_HELD = {getattr(signal, n) for n in ("SIGTERM", "SIGHUP", "SIGINT") if hasattr(signal, n)}


def _die_with_parent(parent_pid):
    if sys.platform.startswith("linux"):
        try:
            ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
        except (OSError, AttributeError):  # no prctl: the parent's own stop still applies
            pass
    if os.getppid() != parent_pid:  # the parent died before the request took effect
        os._exit(1)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # not the parent's handler, inherited through fork
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if hasattr(signal, "pthread_sigmask"):  # held back in the parent while it forked
        signal.pthread_sigmask(signal.SIG_UNBLOCK, _HELD)


@contextmanager
def process_pool(max_workers, mp_context=None):
    """A ``ProcessPoolExecutor`` of ``max_workers`` whose workers die with the parent, stopped at once when the
    block is left by an exception (KeyboardInterrupt and SIGTERM's included)."""
    pool = ProcessPoolExecutor(max_workers=max_workers, mp_context=mp_context, initializer=_die_with_parent,
                               initargs=(os.getpid(),))
    try:
        _start_workers(pool)
        yield pool
    except BaseException:
        stop(pool)
        raise
    pool.shutdown(wait=True)


def _start_workers(pool):
    """Fork the pool's workers now (a first job starts them all with the fork start method), with the signals the
    command handles held back until they exist; a signal that came meanwhile is handled right after."""
    if not hasattr(signal, "pthread_sigmask"):
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, _HELD)
    try:
        pool.submit(int)
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def stop(pool):
    """Cancel a pool's queued jobs and terminate its workers without waiting for the running ones."""
    workers = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for w in workers:
        if w.is_alive():
            w.terminate()
    for w in workers:
        w.join(timeout=5)
