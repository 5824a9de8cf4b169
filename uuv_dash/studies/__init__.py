"""Batch work above the simulator: the evaluation engines (local process pool, Dask), parameter
sweeps, Optuna tuning and their HTML reports. Imports the core, never ``paper`` or ``dashboard``."""
