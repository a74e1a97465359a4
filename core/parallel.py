"""How many threads core's chunked numpy work may use.

numpy releases the GIL inside its loops and matrix products, so splitting a large array job
into chunks run by a thread pool uses every core without copying data to other processes.
"""

import os


def usable_cores() -> int:
    """Cores this process may run on: its CPU affinity where the OS tells it, else cpu_count."""
    if hasattr(os, "sched_getaffinity"):
        return max(1, len(os.sched_getaffinity(0)))
    return max(1, os.cpu_count() or 1)
