"""A typed front for numba's ``njit``: compiled functions keep their Python signatures for mypy.

Everything numba compiles in sim/ goes through ``compiled`` so that the cache
(``cache=True``: compiled once per machine, then loaded in milliseconds) and
the exact floating-point semantics (no ``fastmath``) are the same everywhere.
``error_model="numpy"``: a float division by zero gives inf/nan as in numpy (a
diverging simulation is caught by its fall check) instead of a Python
exception; it spares a check on every division of the inner loops (~15 %).
"""
from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar, cast

import numba

F = TypeVar("F", bound=Callable[..., Any])


def compiled(fn: F) -> F:
    """``numba.njit(cache=True)``; the plain Python function stays reachable as ``.py_func``."""
    return cast(F, numba.njit(cache=True, error_model="numpy")(fn))


def released(fn: F) -> F:
    """As ``compiled``, without the GIL: a compiled call that takes milliseconds on a service thread leaves the
    interpreter to the others (the live loop's thread above all)."""
    return cast(F, numba.njit(cache=True, nogil=True, error_model="numpy")(fn))


def inlined(fn: F) -> F:
    """As ``compiled``, and inlined into each compiled caller by numba itself (``inline="always"``): the one
    definition of a formula that the scalar kernels and the lane kernels' branch-free loops both use (the loops
    stay on the vector units only when no call is left in them)."""
    return cast(F, numba.njit(cache=True, error_model="numpy", inline="always")(fn))


def compiled_parallel(fn: F) -> F:
    """As ``compiled``, with ``prange`` loops spread over the cores, and without the GIL (a service
    thread running a batch leaves the interpreter to the others)."""
    return cast(F, numba.njit(cache=True, parallel=True, nogil=True, error_model="numpy")(fn))
