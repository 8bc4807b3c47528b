"""One way to compile an inner loop: numba, ``nogil``, cached on disk where a cache is writable.

Why one place. The gear fits and the simulator's ray casting both run hot loops that numpy would
run as dozens of temporaries a call; compiled, they run each element once and release the GIL, so
a station's other threads (the bus, the drivers) keep running beside them. The cache lives in
``NUMBA_CACHE_DIR`` when it is set, else in ``__pycache__`` beside the module, else in the user's
cache directory; where none is writable (a read-only systemd unit without its cache directory),
each process compiles anew. ``cormorant warmup`` fills the cache once per installation.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from numba import njit


def jit(fn: Callable[..., Any]) -> Callable[..., Any]:
    """``fn`` compiled without the GIL, cached on disk when some cache directory is writable."""
    try:
        return njit(cache=True, nogil=True)(fn)
    except RuntimeError:  # numba found no writable cache location
        return njit(nogil=True)(fn)


def cache_report(kernels: dict[str, Any]) -> dict[str, object]:
    """Which of the compiled ``kernels`` were loaded from the on-disk cache and which were
    compiled in this process, after they ran once (a restarted node must show no compile)."""
    loaded, compiled, where = [], [], None
    for name, k in kernels.items():
        stats = k.stats
        where = where or stats.cache_path
        (compiled if sum(stats.cache_misses.values()) else loaded).append(name)
    return {"loaded": loaded, "compiled": compiled, "cache_dir": where}
