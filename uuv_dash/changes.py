"""What a config change needs: the one rule beside the schema that the simulator and the
dashboard obey.

* ``hot``: applied at the next control step, the state (t, eta, nu, SMC and PID integrators,
  the MPC's last plan) kept: weights, gains, limits, the plant and its disturbances, the
  reference, the duration, names.
* ``rebuild``: a controller's solver or the time grid is rebuilt, the state and t are kept:
  the horizons Np, Nc (a new QP), the periods T and inner dt (the grid restarts at the
  current t) and the allocation method (a new allocator).
* ``restart``: the run starts again at t = 0: the controller, the initial state, the noise
  seed (they define the run rather than adjust it).

A change of several fields needs the strongest of their classes. ``Simulation.set_config``
does what :func:`classify` says; the dashboard's runner asks it, never decides itself.
"""

from __future__ import annotations

import dataclasses
from enum import StrEnum
from typing import Any

from uuv_dash.config import RunConfig, split_path


class Change(StrEnum):
    """The class of a change, ordered: a stronger one includes what a weaker one does."""

    NONE = "none"
    HOT = "hot"
    REBUILD = "rebuild"
    RESTART = "restart"

    @property
    def rank(self) -> int:
        return _RANK[self]


_RANK = {Change.NONE: 0, Change.HOT: 1, Change.REBUILD: 2, Change.RESTART: 3}

RULES: dict[str, Change] = {
    "schema_version": Change.RESTART,
    "controller": Change.RESTART,
    "initial_state": Change.RESTART,
    "sim.seed": Change.RESTART,
    # an override may reach any field of its controller's run (its start, its horizon): the
    # one class that is right for all of them
    "controller_overrides": Change.RESTART,
    # the plant's state and the number of thrusters change shape: a new run
    "plant": Change.RESTART,
    "thrusters.units": Change.RESTART,
    "thrusters.allocation": Change.REBUILD,
    "mpc.np": Change.REBUILD,
    "mpc.nc": Change.REBUILD,
    "mpc.sample_time": Change.REBUILD,
    "sim.inner_dt": Change.REBUILD,
}
"""Dotted path (a field or a whole section) -> class; the longest matching prefix wins, and a
field matched by none is hot."""


def field_change(dotted: str) -> Change:
    """The class of a change of the field at ``dotted`` (``"mpc.np"``, ``"limits.nu_max[0]"``,
    or a section such as ``"initial_state"``)."""
    parts, _ = split_path(dotted)
    for n in range(len(parts), 0, -1):
        rule = RULES.get(".".join(parts[:n]))
        if rule is not None:
            return rule
    return Change.HOT


def changed_fields(old: Any, new: Any, prefix: str = "") -> list[str]:
    """The dotted paths of the fields that differ between two configs (or sections); a
    section replaced by one of another type (a reference of another kind) is one path."""
    if type(old) is not type(new) or not dataclasses.is_dataclass(old):
        return [prefix.rstrip(".")] if old != new else []
    out: list[str] = []
    for f in dataclasses.fields(old):
        a, b = getattr(old, f.name), getattr(new, f.name)
        if a is b or a == b:
            continue
        if dataclasses.is_dataclass(a):
            out += changed_fields(a, b, f"{prefix}{f.name}.")
        else:
            out.append(f"{prefix}{f.name}")
    return out


def classify(old: RunConfig, new: RunConfig) -> Change:
    """The strongest class over every field that differs (``Change.NONE`` if none does)."""
    strongest = Change.NONE
    for path in changed_fields(old, new):
        change = field_change(path)
        if change.rank > strongest.rank:
            strongest = change
    return strongest
