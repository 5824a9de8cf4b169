"""Browser dashboard (viser + plotly): the only part of uuv_dash that imports either.

Entry points: :class:`~uuv_dash.dashboard.runner.SimRunner` (the simulation thread, usable
without a server) and :func:`~uuv_dash.dashboard.server.serve` / ``Dashboard`` (the web app).
"""
