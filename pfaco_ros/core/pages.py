"""The process's memory pages: numpy's request for transparent huge pages turned off.

numpy asks the kernel for transparent huge pages (``madvise(MADV_HUGEPAGE)``) for every
array of 4 MiB or more. Where the kernel then compacts memory on the fault
(``/sys/kernel/mm/transparent_hugepage/defrag`` = ``madvise``, the default of Ubuntu and
Debian), the first touch of a new array costs several milliseconds per MiB: on this
project's machine a fresh 250 MB array took 0.6-1.8 s to fill with them and 0.1 s
without, and the first plan on a 6.2e7-voxel map (which touches 0.5 GB of new
pheromone) 2.3 s with them and 0.5 s without (docs/performance.md); the ants' walks were
no slower. The executables (``pfaco_plan``, ``planner_node``) call :func:`small_pages`
once at start-up; importing the core changes nothing.
"""

from __future__ import annotations


def small_pages() -> bool:
    """Stop numpy from asking for huge pages for new arrays; return True if it could.

    Uses numpy's own switch (what the environment variable ``NUMPY_MADVISE_HUGEPAGE=0``
    sets at import); a numpy without it is left as it is.
    """
    try:
        from numpy._core.multiarray import _set_madvise_hugepage
    except ImportError:                  # numpy < 2 kept it in numpy.core
        try:
            from numpy.core.multiarray import _set_madvise_hugepage
        except ImportError:
            return False
    _set_madvise_hugepage(False)
    return True
