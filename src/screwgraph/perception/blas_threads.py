"""The thread count of the OpenBLAS builds that numpy and scipy load, read and set at run time.

Usage::

    from screwgraph.perception.blas_threads import limited_blas_threads
    with limited_blas_threads(1):
        mask = segment_click(frame, u, v)      # many small matrix products

The vision prior's matrix products are small (a few thousand points), and OpenBLAS hands each to its
worker threads: when another process keeps a core busy, every product then waits for a thread on that
core (the measurement is in docs/design-measurements.md). ``OPENBLAS_NUM_THREADS=1`` does the same, but only when set before numpy is imported;
this works afterwards, through the libraries' own entry points (found in ``/proc/self/maps``, so on
Linux; elsewhere nothing is changed).
"""

from __future__ import annotations

import ctypes
import functools
from contextlib import contextmanager
from pathlib import Path

#: (set, get) entry point names of the OpenBLAS builds numpy and scipy ship, tried in this order.
_ENTRY_POINTS = (("scipy_openblas_set_num_threads64_", "scipy_openblas_get_num_threads64_"),
                 ("scipy_openblas_set_num_threads", "scipy_openblas_get_num_threads"),
                 ("openblas_set_num_threads64_", "openblas_get_num_threads64_"),
                 ("openblas_set_num_threads", "openblas_get_num_threads"))


@functools.lru_cache(maxsize=None)
def _libraries(paths: tuple[str, ...]) -> tuple[tuple[str, object, object], ...]:
    found = []
    for path in paths:
        try:
            library = ctypes.CDLL(path)
        except OSError:
            continue
        for set_name, get_name in _ENTRY_POINTS:
            if hasattr(library, set_name) and hasattr(library, get_name):
                getter = getattr(library, get_name)
                getter.restype = ctypes.c_int
                found.append((Path(path).name, getattr(library, set_name), getter))
                break
    return tuple(found)


def openblas_libraries() -> tuple[tuple[str, object, object], ...]:
    """``(file name, set_num_threads, get_num_threads)`` of every OpenBLAS loaded in this process."""
    try:
        with open("/proc/self/maps") as maps:
            paths = tuple(sorted({line.split()[-1] for line in maps if "openblas" in line.lower() and "/" in line}))
    except OSError:
        return ()
    return _libraries(paths)


def set_blas_threads(n: int) -> list[str]:
    """Set every loaded OpenBLAS to ``n`` threads; returns the names of the libraries set."""
    done = []
    for name, setter, _ in openblas_libraries():
        setter(int(n))
        done.append(name)
    return done


@contextmanager
def limited_blas_threads(n: int = 1):
    """Run the block with every loaded OpenBLAS on at most ``n`` threads, then restore each one's count."""
    libraries = openblas_libraries()
    before = [getter() for _, _, getter in libraries]
    for (_, setter, _), threads in zip(libraries, before):
        setter(min(int(n), threads) if threads > 0 else int(n))
    try:
        yield
    finally:
        for (_, setter, _), threads in zip(libraries, before):
            setter(threads)
