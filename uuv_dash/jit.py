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

A kernel that calls kernels of other files (the simulator's period kernel calls the SMC, the
allocation, the PID and the RK4) has a caveat: numba's cache is keyed on the kernel's own file
only, and the cached code has the callees compiled into it, so an edit of a callee's file would
leave a stale kernel in use. Such a kernel is therefore cached in a folder named after a hash
of those other files (``kernels-<hash>`` in the module's ``__pycache__``, or under
``NUMBA_CACHE_DIR`` if that is set): an edit of any of them leads to a fresh compilation.
Callees are found by the global names the kernel uses, so call other kernels by their imported
name (``smc_law(...)``, not ``smc.smc_law(...)``). Each edit leaves the previous folder behind;
:func:`prune_stale_caches` removes those that no kernel of this process uses.
"""

from __future__ import annotations

import hashlib
import inspect
import os
import shutil
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any, TypeVar

import numba
import numba.extending
import numpy as np

F = TypeVar("F", bound=Callable[..., Any])
PREFIX = "kernels-"
_LIVE: dict[str, set[str]] = {}
"""Cache folders in use by this process's kernels: base folder -> names of kernels-<hash>."""


def kernel(fn: F) -> F:
    """``fn`` compiled in nopython mode with the options above."""
    own = inspect.getfile(fn)
    with _cache_keyed_on(sorted(_kernel_files(fn) - {own}), own):
        return numba.njit(cache=True, error_model="numpy", nogil=True)(fn)  # type: ignore[no-any-return]


def _kernel_files(fn: Callable[..., Any]) -> set[str]:
    """The source files of ``fn`` and of every kernel it calls by a global name, recursively."""
    files = {inspect.getfile(fn)}
    for name in fn.__code__.co_names:
        callee = fn.__globals__.get(name)
        if numba.extending.is_jitted(callee):
            files |= _kernel_files(callee.py_func)
    return files


@contextmanager
def _cache_keyed_on(files: list[str], own: str) -> Iterator[None]:
    """While a kernel is decorated (numba picks its cache folder then): a cache folder named
    after the contents of ``files``, if there are any."""
    if not files:
        yield
        return
    digest = hashlib.sha256()
    for path in files:
        with open(path, "rb") as f:
            digest.update(os.path.basename(path).encode() + b"\0" + f.read())
    previous = numba.config.CACHE_DIR
    base = previous or os.path.join(os.path.dirname(own), "__pycache__")
    name = PREFIX + digest.hexdigest()[:16]
    _LIVE.setdefault(base, set()).add(name)
    numba.config.CACHE_DIR = os.path.join(base, name)
    try:
        yield
    finally:
        numba.config.CACHE_DIR = previous


def prune_stale_caches(min_age_s: float = 3600.0) -> list[str]:
    """Delete the ``kernels-<hash>`` folders beside this process's that none of its kernels use
    and that were last written more than ``min_age_s`` ago; return the paths deleted.

    The age guard spares a folder another process (other code, same install) may still be
    filling. Errors (a read-only install, a folder deleted meanwhile) are ignored: pruning is
    housekeeping, never a reason to stop.
    """
    deleted = []
    now = time.time()
    for base, live in list(_LIVE.items()):
        try:
            entries = list(os.scandir(base))
        except OSError:
            continue
        for entry in entries:
            if not entry.name.startswith(PREFIX) or entry.name in live:
                continue
            try:
                if not entry.is_dir(follow_symlinks=False):
                    continue
                if now - entry.stat(follow_symlinks=False).st_mtime < min_age_s:
                    continue
                shutil.rmtree(entry.path)
                deleted.append(entry.path)
            except OSError:
                continue
    return deleted


def floats(v: Any, shape: tuple[int, ...] | None = None) -> np.ndarray:
    """``v`` as a C-contiguous, writable float64 array, broadcast to ``shape`` if given.

    That is the one array type the kernels are called with: numba compiles (and caches) one
    specialisation per argument type, and a read-only or strided array would be another one.
    """
    a = np.asarray(v, dtype=np.float64)
    if shape is not None and a.shape != shape:
        a = np.broadcast_to(a, shape)
    if not (a.flags.c_contiguous and a.flags.writeable):
        a = a.copy(order="C")
    return a


@numba.extending.intrinsic
def fma(typingctx: Any, a: Any, b: Any, c: Any) -> Any:
    """a * b + c rounded once (a fused multiply-add), in compiled code: what OpenBLAS's matrix
    -vector kernels compute on this machine's CPUs, so a kernel that replaces a numpy ``@`` of
    a small matrix gives its floats (``baselines.backstepping_command``)."""
    sig = numba.types.float64(numba.types.float64, numba.types.float64, numba.types.float64)

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        return builder.fma(*args)

    return sig, codegen
