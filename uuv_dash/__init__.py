"""uuv-dash: cascaded MPC + adaptive sliding-mode trajectory tracking of a 4-DOF UUV.

The core modules (config, vehicle, allocation, reference, mpc, smc, baselines, sim, metrics)
never import viser or plotly; the browser dashboard lives in ``uuv_dash.dashboard``.
"""

__version__ = "0.1.0"
