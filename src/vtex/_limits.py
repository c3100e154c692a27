"""Memory: how much is available, and refusing work that will not fit before it starts."""

from __future__ import annotations

import os


def memory_available() -> int | None:
    """Bytes of memory available now: /proc/meminfo's MemAvailable (else the free pages),
    capped by a cgroup v2 limit when there is one; None when unknown."""
    available = None
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    available = int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    if available is None:
        try:
            available = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
        except (AttributeError, OSError, ValueError):
            pass
    try:  # a container's limit may be far below the machine's memory
        with open("/sys/fs/cgroup/memory.max") as f, open("/sys/fs/cgroup/memory.current") as g:
            limit, used = f.read().strip(), int(g.read())
        if limit != "max":
            # memory.current counts the page cache too, which the kernel gives back on demand
            with open("/sys/fs/cgroup/memory.stat") as f:
                stats = dict(line.split() for line in f if line.count(" ") == 1)
            used -= int(stats.get("inactive_file", 0))
            available = min(available or int(limit), max(int(limit) - used, 0))
    except (OSError, ValueError):
        pass
    return available


def check_memory(nbytes: float, what: str, fix: str) -> None:
    """Raise ValueError if `what` (needing about `nbytes`) will not fit in the memory available;
    the message gives the estimate, what is available, and `fix`."""
    available = memory_available()
    if available is not None and nbytes > available:
        nbytes = min(nbytes, 1e300)  # an estimate past floats still prints
        raise ValueError(f"{what} needs about {nbytes / 2**30:.1f} GiB of memory, more than the "
                         f"{max(available, 0) / 2**30:.1f} GiB available: {fix}")
