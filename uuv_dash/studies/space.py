"""The search space of sweeps, tuning and the dashboard's tuning panel: one source of ranges.

A :class:`Range` is the interval of one scalar field (a vector is searched per element).
``search_ranges`` gives each tuned field its default range from the schema
(``config.path_meta``): a field marked ``log`` (weights, gains) spans one decade either side
of its schema default on a log scale, within its bounds; any other field its schema bounds, if
they are finite and narrow. ``parse_range`` reads ``FIELD=LO:HI[:log]`` (``sweep --sample``,
``tune --range``), which narrows a default. ``latin_hypercube`` draws a sweep's sample.
``suggest`` is a study's draw of a range. ``GROUPS`` are the parameter groups the dashboard
offers, ``group_ranges`` their ranges.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from uuv_dash import config as cfgmod
from uuv_dash.studies.command import BadInputError, check_field

if TYPE_CHECKING:
    import optuna

LOG_SPAN = 10.0
"""A log-scale field is searched from its default / LOG_SPAN to its default x LOG_SPAN."""


@dataclass(frozen=True)
class Range:
    """A search interval of one scalar field; ``log`` draws it on a log scale."""

    field: str
    lo: float
    hi: float
    log: bool = False
    integer: bool = False

    def at(self, u: float) -> float | int:
        """The value at fraction ``u`` in [0, 1) of the interval."""
        if self.log:
            x = math.exp(math.log(self.lo) + u * (math.log(self.hi) - math.log(self.lo)))
        else:
            x = self.lo + u * (self.hi - self.lo)
        return min(round(x), int(self.hi)) if self.integer else x


def parse_bounds(raw: str, field: str, option: str, log_ok: bool = True
                 ) -> tuple[float, float, bool]:
    """``LO:HI[:log]`` -> ``(lo, hi, log)``: finite numbers with LO < HI (BadInputError naming
    ``field``); ``:log`` only where ``log_ok``."""
    parts = raw.split(":")
    log = len(parts) == 3 and parts[2] == "log" and log_ok
    if len(parts) not in (2, 3) or (len(parts) == 3 and not log):
        shape = "LO:HI or LO:HI:log" if log_ok else "LO:HI"
        raise BadInputError(f"{option} {field}: expected {shape}, got {raw!r}")
    try:
        lo, hi = float(parts[0]), float(parts[1])
    except ValueError:
        raise BadInputError(f"{option} {field}: LO and HI must be numbers, got {raw!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise BadInputError(f"{option} {field}: LO and HI must be finite, got {raw!r}")
    if lo >= hi:
        raise BadInputError(f"{option} {field}: LO must be < HI, got {lo:g} >= {hi:g}")
    return lo, hi, log


def parse_range(text: str, option: str = "--sample") -> list[Range]:
    """``FIELD=LO:HI[:log]`` -> one Range per scalar (a vector field gives one per element)."""
    field, sep, raw = text.partition("=")
    field = field.strip()
    if not sep or not field:
        raise BadInputError(f"{option} expects FIELD=LO:HI[:log], got {text!r}")
    meta = check_field(field, option)
    lo, hi, log = parse_bounds(raw, field, option)
    if log and lo <= 0:
        raise BadInputError(f"{option} {field}: a log range needs LO > 0, got {lo:g}")
    if meta["item"] not in ("float", "int"):
        raise BadInputError(f"{option} {field}: cannot draw a {meta['item']} field (use --vary)")
    if meta["vector"] and meta["length"] is None:
        raise BadInputError(f"{option} {field}: a list of variable length; give one element, "
                       f"e.g. {field}[0]")
    fields = [f"{field}[{i}]" for i in range(meta["length"])] if meta["vector"] \
        else [field]
    return [Range(f, lo, hi, log, meta["item"] == "int") for f in fields]


def suggest(trial: optuna.Trial, r: Range) -> float | int:
    """Optuna's draw of ``r`` for ``trial`` (an integer range as an integer), the one way a
    study (``tune``, ``calibrate``) samples a range."""
    if r.integer:
        return trial.suggest_int(r.field, int(r.lo), int(r.hi), log=r.log)
    return trial.suggest_float(r.field, r.lo, r.hi, log=r.log)


def latin_hypercube(n: int, d: int, seed: int) -> list[list[float]]:
    """``n`` points in [0, 1)^d, one in each of n equal slices of every axis (seeded)."""
    import numpy as np

    rng = np.random.default_rng(seed)
    cols = [(rng.permutation(n) + rng.random(n)) / n for _ in range(d)]
    return [[float(c[i]) for c in cols] for i in range(n)]


def search_ranges(params: Sequence[str], narrowed: Sequence[Range] = ()) -> list[Range]:
    """One Range per scalar of ``params`` (vectors per element), from the schema, with
    ``narrowed`` (parsed ``--range``, one per element) replacing the default of its element."""
    # An element --range gives needs no default range (a field without finite, narrow
    # bounds is tunable once its range is given).
    given = {r.field for r in narrowed}
    out: list[tuple[str, Range | None]] = []
    for name in params:
        meta = check_field(name, "--params")
        if meta["item"] not in ("float", "int"):
            raise BadInputError(f"--params {name}: cannot tune a {meta['item']} field")
        if meta["vector"] and meta["length"] is None:
            raise BadInputError(f"--params {name}: a list of variable length; give its elements")
        elements = ([(f"{name}[{i}]", meta["default"][i]) for i in range(meta["length"])]
                    if meta["vector"] else [(name, meta["default"])])
        for element, default in elements:
            out.append((element, None if element in given
                        else _default_range(element, default, meta)))
    by_name = dict(out)
    for r in narrowed:
        if r.field not in by_name:
            raise BadInputError(f"--range {r.field}: not one of the tuned parameters")
        meta = cfgmod.path_meta(r.field)
        if (meta["lo"] is not None and r.lo < meta["lo"]) or (
                meta["hi"] is not None and r.hi > meta["hi"]):
            raise BadInputError(f"--range {r.field}: {r.lo:g}:{r.hi:g} leaves the field's bounds "
                           f"[{meta['lo']:g}, {meta['hi']:g}]")
        before = by_name[r.field]
        by_name[r.field] = Range(r.field, r.lo, r.hi,
                                 r.log or (before.log if before else bool(meta.get("log"))),
                                 before.integer if before else meta["item"] == "int")
    ranges = [by_name[field] for field, _ in out]
    assert all(r is not None for r in ranges)  # every element without a default was given
    return [r for r in ranges if r is not None]


def _default_range(element: str, default: float, meta: dict[str, Any]) -> Range:
    lo, hi, integer = meta["lo"], meta["hi"], meta["item"] == "int"
    if meta.get("log") and default > 0:
        a, b = default / LOG_SPAN, default * LOG_SPAN
        a = max(a, lo) if lo is not None else a
        b = min(b, hi) if hi is not None else b
        if meta.get("open_lo") and lo is not None and a <= lo:
            a = lo * (1 + 1e-9) if lo > 0 else default / LOG_SPAN
        return Range(element, a, b, True, integer)
    if lo is None or hi is None or hi - lo > 1e4 or hi <= lo:
        raise BadInputError(f"--params {element}: no default search range; give --range "
                       f"{element}=LO:HI")
    return Range(element, lo, hi, False, integer)


# --- the dashboard's parameter groups ---------------------------------------------------------

GROUPS: dict[str, tuple[str, ...]] = {
    "MPC weights": ("mpc.q", "mpc.r"),
    "horizons": ("mpc.np", "mpc.nc"),
    "SMC gains": ("smc.lam", "smc.k", "smc.gamma"),
    "limits": ("limits.nu_max", "limits.dnu_max"),
}
"""Parameter group -> the config fields it tunes (every element of a vector)."""
DEFAULT_GROUPS = {"MPC weights": True, "horizons": True, "SMC gains": True, "limits": False}
"""Tuned unless unticked; the limits are a requirement of the vehicle, not a tuning knob."""
HORIZONS = ((5, 30), (1, 10))
"""Np and Nc search intervals: the schema allows 1..100, which is mostly slow or refused."""
LIMIT_SPAN = 2.0
"""A tuned limit is searched from its current value / LIMIT_SPAN to x LIMIT_SPAN."""


def group_ranges(base: cfgmod.RunConfig, groups: Sequence[str]) -> list[Range]:
    """The search ranges of the parameter ``groups`` around ``base``: the schema's, with the
    horizons narrowed to :data:`HORIZONS` and each limit to its value / x :data:`LIMIT_SPAN`."""
    params = [p for g in groups for p in GROUPS[g]]
    narrowed = []
    if "horizons" in groups:
        (np_lo, np_hi), (nc_lo, nc_hi) = HORIZONS
        narrowed += [Range("mpc.np", np_lo, np_hi, False, True),
                     Range("mpc.nc", nc_lo, nc_hi, False, True)]
    if "limits" in groups:
        for name in GROUPS["limits"]:
            for i, value in enumerate(getattr(base.limits, name.split(".")[1])):
                narrowed.append(Range(f"{name}[{i}]", value / LIMIT_SPAN, value * LIMIT_SPAN))
    # A draw with Nc > Np is refused by the schema: that trial is failed (infeasible), not run.
    return search_ranges(params, narrowed)
