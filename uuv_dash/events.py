"""What changes in the plant during a run: thruster health and the disturbance schedule.

Pure functions of the config and the time t (s), vectorised over an array of times so that the
simulator evaluates a whole control period at once (one row per inner step, each step's values
taken at its start and held through its RK4 stages).

* Thruster efficiency (``faults``, docs/plant.md): e_i(t) = ``efficiency[i]`` times the
  efficiency of thruster i's latest event with ``at <= t`` (1 before any; of equal times the
  later entry wins). The plant applies it; the allocation sees it only if ``faults.aware``.
* Disturbance (``disturbance.schedule``): before the first step the constant ``current`` and
  ``tau``; from each step's ``at`` on, a linear ramp over ``ramp_s`` from the values in force at
  that moment (mid-ramp, if the previous step is still ramping) to the step's own.
"""

from __future__ import annotations

import numpy as np

from uuv_dash.config import DisturbanceConfig, FaultsConfig

Array = np.ndarray


def efficiencies(faults: FaultsConfig, times: Array) -> Array:
    """Thruster efficiencies at ``times`` (n,): shape (n, N), each in [0, 1], one column per
    thruster (N = len(faults.efficiency), which the config holds to the vehicle's count)."""
    t = np.atleast_1d(np.asarray(times, dtype=float))
    event = np.ones((len(t), len(faults.efficiency)))
    for ev in sorted(faults.events, key=lambda ev: ev.at):  # stable: equal times keep order
        event[t >= ev.at, ev.thruster - 1] = ev.efficiency
    return event * np.asarray(faults.efficiency, dtype=float)[None, :]


def efficiency_at(faults: FaultsConfig, t: float) -> Array:
    """Thruster efficiencies (N,) at one time t (s)."""
    return efficiencies(faults, np.array([t]))[0]


def disturbance(dist: DisturbanceConfig, times: Array) -> tuple[Array, Array]:
    """Earth-frame current (n, 3), m/s, and body-frame force disturbance (n, 4), N and N m, at
    ``times`` (n,)."""
    t = np.atleast_1d(np.asarray(times, dtype=float))
    value = np.tile(np.concatenate((dist.current, dist.tau)), (len(t), 1))
    start = value[0].copy() if len(t) else np.concatenate((dist.current, dist.tau))
    prev_at, prev_ramp, prev_target = 0.0, 0.0, start.copy()
    for step in dist.schedule:  # times strictly increasing (validated)
        # where the previous step's ramp had got to when this one starts
        start = start + _ramp(step.at - prev_at, prev_ramp) * (prev_target - start)
        target = np.concatenate((step.current, step.tau))
        on = t >= step.at
        value[on] = start + _ramp(t[on] - step.at, step.ramp_s)[:, None] * (target - start)
        prev_at, prev_ramp, prev_target = step.at, step.ramp_s, target
    return value[:, :3], value[:, 3:]


def _ramp(elapsed: Array | float, ramp_s: float) -> Array:
    """Fraction of a ramp of ``ramp_s`` (s) done after ``elapsed`` (s): 1 for a step."""
    if ramp_s <= 0.0:
        return np.ones_like(np.asarray(elapsed, dtype=float))
    return np.clip(np.asarray(elapsed, dtype=float) / ramp_s, 0.0, 1.0)


def disturbance_at(dist: DisturbanceConfig, t: float) -> tuple[Array, Array]:
    """Current (3,) and force disturbance (4,) at one time t (s)."""
    current, tau = disturbance(dist, np.array([t]))
    return current[0], tau[0]
