"""The project's one way to compile a numeric kernel: ``numba.njit`` with fixed options.

Why compiled kernels at all: the closed loop works on 4- and 5-vectors and a 20-variable QP,
where numpy's fixed cost per call (about 0.3-1 us) is many times the arithmetic. A kernel does a
whole inner control period, or a whole condensing, in one call (docs/performance.md).

The options, and why:

* ``cache=True``: compiled code is kept beside the module (or in numba's user cache when that
  folder is read-only), so only the first process after an install or an edit pays the
  compilation (a few seconds); later ones load it in a fraction of a second.
* ``error_model="numpy"``: a division by zero gives inf or NaN as numpy does, instead of
  raising; a blown-up run must reach its "diverged" status, not an exception.
* ``nogil=True``: the dashboard's simulation thread releases the GIL while it computes, so the
  web server's threads stay responsive.
* no ``fastmath``: IEEE semantics and the written order of operations, so a kernel gives the
  same floats as the same arithmetic in Python.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar

import numba

F = TypeVar("F", bound=Callable[..., Any])


def kernel(fn: F) -> F:
    """``fn`` compiled in nopython mode with the options above."""
    return numba.njit(cache=True, error_model="numpy", nogil=True)(fn)  # type: ignore[no-any-return]
