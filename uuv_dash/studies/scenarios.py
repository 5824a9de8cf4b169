"""Perturbed copies of one config: the scenarios a robustness check or a robust study runs.

A scenario is the base config with some fields drawn from ranges (``--sample FIELD=LO:HI``,
the syntax of ``sweep``) and, optionally, every combination of listed values (``--vary``).
Besides the config's own fields, three groups of derived fields describe what a user means
rather than how the config stores it:

- ``current.speed`` (m/s) and ``current.direction`` (rad, from north towards east): a
  horizontal ocean current, written to ``disturbance.current`` as
  ``[speed cos(direction), speed sin(direction), 0]``. A sampled speed without a sampled
  direction draws the direction over the full circle; ``--current SPEED`` fixes the speed.
- ``fault.thruster`` (1..N), ``fault.at`` (s) and ``fault.efficiency`` (0..1): one scripted
  thruster fault appended to ``faults.events``. Unsampled parts default to a drawn thruster,
  ``at = 0`` and ``efficiency = 0`` (a dead thruster).

Every scenario also gets its own ``sim.seed`` (a measurement-noise realisation), drawn from the
study's seed, so the same seed gives the same scenarios: common random numbers across the
trials of a study and across a resumed one.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from uuv_dash import config as cfgmod
from uuv_dash.studies.command import BadInputError
from uuv_dash.studies.space import Range, latin_hypercube, parse_bounds, parse_range

TWO_PI = 2.0 * math.pi
DERIVED: dict[str, tuple[float, float, bool]] = {
    "current.speed": (0.0, 5.0, False),
    "current.direction": (-TWO_PI, TWO_PI, False),
    "fault.thruster": (1.0, 64.0, True),
    "fault.at": (0.0, 1e5, False),
    "fault.efficiency": (0.0, 1.0, False),
}
"""Derived field -> (lowest, highest, integer): what ``--sample`` accepts beside config fields."""


@dataclass(frozen=True)
class Scenario:
    """One perturbed run: its drawn values (field -> value, derived fields as given) and the
    config they make (``config_json``, validated)."""

    index: int
    values: dict[str, Any]
    config_json: str


def parse_sample(text: str) -> list[Range]:
    """``FIELD=LO:HI[:log]`` for a config field or a derived one (BadInputError names it)."""
    field = text.partition("=")[0].strip()
    if field not in DERIVED:
        return parse_range(text)
    lowest, highest, integer = DERIVED[field]
    lo, hi, _ = parse_bounds(text.partition("=")[2], field, "--sample", log_ok=False)
    if lo < lowest or hi > highest:
        raise BadInputError(f"--sample {field}: {lo:g}:{hi:g} leaves [{lowest:g}, {highest:g}]")
    return [Range(field, lo, hi, False, integer)]


def _thrusters(base: cfgmod.RunConfig) -> int:
    """The number of thrusters the base config's vehicle has."""
    return len(base.faults.efficiency)


def _implied(ranges: Sequence[Range], base: cfgmod.RunConfig, current: float | None
             ) -> list[Range]:
    """The ranges with the ones the derived fields imply added (a direction for a current, a
    thruster for a fault)."""
    names = {r.field for r in ranges}
    out = list(ranges)
    if ("current.speed" in names or current is not None) and "current.direction" not in names:
        out.append(Range("current.direction", 0.0, TWO_PI))
    if any(n.startswith("fault.") for n in names) and "fault.thruster" not in names:
        n = _thrusters(base)
        out.append(Range("fault.thruster", 1.0, float(n), False, True))
    return out


def to_config_values(values: dict[str, Any], base: cfgmod.RunConfig,
                     current: float | None = None) -> dict[str, Any]:
    """Drawn values (derived fields included) -> config assignments (dotted path -> value)."""
    out = {k: v for k, v in values.items() if k not in DERIVED}
    speed = values.get("current.speed", current)
    if speed is not None:
        d = float(values.get("current.direction", 0.0))
        out["disturbance.current"] = [speed * math.cos(d), speed * math.sin(d), 0.0]
    elif "current.direction" in values:
        raise BadInputError("--sample current.direction: needs current.speed or --current")
    if any(k.startswith("fault.") for k in values):
        thruster = int(values.get("fault.thruster", 1))
        if not 1 <= thruster <= _thrusters(base):
            raise BadInputError(f"--sample fault.thruster: the vehicle has {_thrusters(base)} "
                                f"thrusters, got {thruster}")
        event = {"thruster": thruster, "at": float(values.get("fault.at", 0.0)),
                 "efficiency": float(values.get("fault.efficiency", 0.0))}
        events = [cfgmod.to_dict(e) for e in base.faults.events]
        out["faults.events"] = sorted([*events, event], key=lambda e: e["at"])
    return out


def draw(base: cfgmod.RunConfig, sample: Sequence[Range], samples: int, seed: int = 0,
         vary: Sequence[tuple[str, list[Any]]] = (), current: float | None = None
         ) -> list[Scenario]:
    """``samples`` Latin-hypercube draws of ``sample`` (times every ``vary`` combination), each
    a validated config with its own noise seed; the same arguments give the same scenarios."""
    if samples < 1:
        raise BadInputError(f"--samples: need at least 1, got {samples}")
    if current is not None and not 0.0 <= current <= DERIVED["current.speed"][1]:
        raise BadInputError(f"--current: a speed in [0, 5] m/s, got {current:g}")
    names = [r.field for r in sample] + [f for f, _ in vary]
    dupes = sorted({f for f in names if names.count(f) > 1})
    if dupes:
        raise BadInputError(f"{dupes[0]}: given more than once")
    ranges = _implied(sample, base, current)
    grid: list[dict[str, Any]] = [{}]
    for field, values in vary:
        grid = [g | {field: v} for g in grid for v in values]
    draws = latin_hypercube(samples, len(ranges), seed) if ranges else [[]] * samples
    noise_seeds = np.random.default_rng([seed, 0x5CE7]).integers(0, 2**32 - 1, len(grid) * samples)
    out: list[Scenario] = []
    for g in grid:
        for point in draws:
            values = g | {r.field: r.at(u) for r, u in zip(ranges, point, strict=True)}
            i = len(out)
            assign = to_config_values(values, base, current)
            assign["sim.seed"] = int(noise_seeds[i])
            try:
                cfg = cfgmod.with_values(base, assign)
            except cfgmod.ConfigError as err:
                shown = json.dumps({k: values[k] for k in values})
                raise BadInputError(f"{err} (scenario {i}: {shown})") from None
            out.append(Scenario(i, values, cfgmod.dumps(cfg)))
    return out


def preset_scenarios(presets: Sequence[tuple[str, str]], sample: Sequence[Range], count: int,
                     seed: int, current: float | None = None, tuned: Sequence[str] = ()
                     ) -> tuple[tuple[str, str], ...]:
    """``count`` scenarios of each preset, ``(f"{preset}~{k}", config JSON)``: the same drawn
    values for every preset (one draw, applied to each), so presets and trials are compared on
    the same perturbations. A drawn field that is also ``tuned`` is refused."""
    if count < 1:
        raise BadInputError(f"--scenarios: need at least 1, got {count}")
    if not sample and current is None:
        raise BadInputError("--scenarios: give what to perturb, --sample FIELD=LO:HI or "
                            "--current SPEED")
    clash = sorted({r.field.split("[")[0] for r in sample}
                   & {t.split("[")[0] for t in tuned})
    if clash:
        raise BadInputError(f"--sample {clash[0]}: also a tuned parameter")
    out: list[tuple[str, str]] = []
    for name, js in presets:
        for s in draw(cfgmod.loads(js), sample, count, seed, current=current):
            out.append((f"{name}~{s.index}", s.config_json))
    return tuple(out)


DEFAULT_PERTURBATION = ("disturbance.mass_mismatch=-0.2:0.2 disturbance.damping_mismatch=-0.2:0.2 "
                        "current=0.3")
"""The worked example's perturbation (docs/tuning.md): +-20 % mass and damping mismatch and a
0.3 m/s current of drawn direction."""


def parse_perturbation(text: str) -> tuple[list[Range], float | None]:
    """A perturbation written on one line, as the dashboard takes it: space-separated
    ``FIELD=LO:HI[:log]`` draws (``--sample``) and ``current=SPEED`` (``--current``)."""
    ranges: list[Range] = []
    current = None
    for token in text.split():
        if token.startswith("current="):
            try:
                current = float(token.partition("=")[2])
            except ValueError:
                raise BadInputError(f"current: a speed in m/s, got {token!r}") from None
            if not 0.0 <= current <= DERIVED["current.speed"][1]:
                raise BadInputError(f"current: a speed in [0, 5] m/s, got {current:g}")
        else:
            ranges.extend(parse_sample(token))
    if not ranges and current is None:
        raise BadInputError("perturbation: nothing to perturb (e.g. "
                            f"{DEFAULT_PERTURBATION!r})")
    return ranges, current
