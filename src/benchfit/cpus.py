"""How many CPUs this process may use: the default worker count of every process pool."""

import os


def available_cpus():
    """The CPUs this process may run on (its affinity where the platform has one), at least 1."""
    if hasattr(os, "sched_getaffinity"):
        return max(1, len(os.sched_getaffinity(0)))
    return os.cpu_count() or 1
