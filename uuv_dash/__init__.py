"""uuv-dash: cascaded MPC + adaptive sliding-mode trajectory tracking of a 4-DOF UUV.

The core modules (config, vehicle, allocation, reference, mpc, smc, baselines, sim, metrics)
never import viser or plotly; the browser dashboard lives in ``uuv_dash.dashboard``.
"""

import os

# The one place that sets it: the QPs are small (at most a few hundred variables), so a
# threaded BLAS only adds hand-off latency, and under load its threads stall a step by
# milliseconds (docs/performance.md). It must be set before numpy loads, and every entry point
# (the command line, app.py, the benchmarks) imports this package first; an explicit setting
# in the environment wins.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

__version__ = "0.1.0"
