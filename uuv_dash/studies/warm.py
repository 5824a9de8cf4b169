"""Imported by the local pool's fork server before it forks any worker (``batch.WARM_MODULE``).

A module, not a function, because that is what ``multiprocessing``'s fork server preloads. It
sets one BLAS thread before numpy loads, imports the simulator and loads (or compiles) every
compiled kernel a run uses, once: each worker forked from the server then has them in memory,
and its ``worker_init`` finds them loaded. Only what a run needs is imported here (the
simulator, the metrics and ``batch.evaluate``'s config codec); the driver's own modules
(a CLI command, Optuna, a report) stay out of the workers.
"""

import contextlib

from uuv_dash.studies.batch import blas_env

blas_env()

from uuv_dash import config, metrics  # noqa: E402, F401  (what evaluate imports per run)
from uuv_dash.sim import compile_kernels  # noqa: E402

with contextlib.suppress(Exception):  # a worker then loads them itself and reports the error
    compile_kernels()
