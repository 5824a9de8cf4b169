"""Performance benchmarks of uuv_dash: ``python -m benchmarks [--quick] [--out PATH]``.

Four tables, all measured in one run so that their ratios compare like with like on a noisy
machine:

* ``mpc_step``: our whole MPC step against PIQP's bare update + solve of the same QPs;
* ``peers``: the same QP sequence through cvxpy + OSQP, OSQP alone and CasADi (IPOPT, qpOASES);
* ``closed_loop``: real-time factor of every controller on the paper's presets, headless;
* ``dashboard_runner``: CPU used by the dashboard's simulation thread at real time.

``docs/performance.md`` shows the committed results and what they mean.
"""
