"""The paper's unknowns: what the paper does not publish, each with a plausible range and the
reason for it (:data:`UNKNOWNS`), and how a set of their values is written into a config
(:func:`apply` for one controller's run, :func:`calibrated` for a preset) and read back from
one (:func:`values_of`). ``calibrate`` fits them; docs/paper.md, "Calibration", has the ranges.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from uuv_dash import config as cfgmod
from uuv_dash.studies.space import Range, suggest

if TYPE_CHECKING:
    import optuna

Values = dict[str, Any]
"""unknown name -> value."""


@dataclass(frozen=True)
class Unknown:
    """One unknown of the paper: a range (or choices), today's assumed value, and why."""

    name: str
    lo: float = 0.0
    hi: float = 0.0
    assumed: float | str = 0.0
    reason: str = ""
    log: bool = False
    choices: tuple[str, ...] = ()

    @property
    def range(self) -> Range:
        """The search interval of a numeric unknown (``studies.space``, as sweeps and tuning)."""
        return Range(self.name, self.lo, self.hi, self.log)

    def suggest(self, trial: optuna.Trial) -> float | str:
        if self.choices:
            return trial.suggest_categorical(self.name, self.choices)
        return suggest(trial, self.range)


_ADDED = "hull of 60 kg and 1.0 x 0.6 x 0.5 m; +-50 % of the assumed value (docs/paper.md)"
_DAMP = "sized for about 1.5 m/s, 0.55 m/s and 2 rad/s at full thrust; +-50 % of the assumed"
_HOLD = ("how the 0.1 s command reaches the 0.01 s inner loop is not stated: a ramp "
         "(feed-forward of its rate) or a held step")
UNKNOWNS: tuple[Unknown, ...] = (
    Unknown("X_udot", -45.0, -15.0, -30.0, _ADDED),
    Unknown("Y_vdot", -75.0, -25.0, -50.0, _ADDED),
    Unknown("Z_wdot", -105.0, -35.0, -70.0, _ADDED),
    Unknown("N_rdot", -6.0, -2.0, -4.0, _ADDED),
    Unknown("X_u", 10.0, 30.0, 20.0, _DAMP),
    Unknown("Y_v", 15.0, 45.0, 30.0, _DAMP),
    Unknown("Z_w", 20.0, 60.0, 40.0, _DAMP),
    Unknown("N_r", 5.0, 15.0, 10.0, _DAMP),
    Unknown("X_uu", 75.0, 225.0, 150.0, _DAMP),
    Unknown("Y_vv", 125.0, 375.0, 250.0, _DAMP),
    Unknown("Z_ww", 175.0, 525.0, 350.0, _DAMP),
    Unknown("N_rr", 20.0, 60.0, 40.0, _DAMP),
    Unknown("alpha_deg", 30.0, 50.0, 45.0,
            "Fig. 6 is missing; 31 deg matches the brochure's 42/25 kgf forward/lateral ratio, "
            "45 deg is the symmetric reading"),
    Unknown("lx", 0.2, 0.5, 0.35, "thrusters inside the hull's 1.0 m length"),
    Unknown("ly", 0.1, 0.3, 0.22, "thrusters inside the hull's 0.6 m beam"),
    Unknown("bs_k", 4.0, 16.0, 12.0,
            "the paper prints k1 = k2 = k3 = 12, but its 'nearly 5 m/s' surge and 4 rad/s "
            "yaw rate are what about 5 gives on our law"),
    Unknown("bs_lam", 0.1, 2.0, 1.0, "the inner loop's Lambda under backstepping is not "
            "given (1/s)", log=True),
    Unknown("bs_k_ratio", 0.05, 2.0, 1.0, "the inner loop's K in surge and sway under "
            "backstepping, as a multiple of M (1/s); not given", log=True),
    Unknown("bs_kz_ratio", 0.05, 2.0, 1.0, "the same in heave, which alone drives T5",
            log=True),
    Unknown("bs_kr_ratio", 0.05, 2.0, 1.0, "the same in yaw, which alone tells T1 from T3 "
            "and T2 from T4", log=True),
    Unknown("bs_gamma_ratio", 0.02, 1.0, 0.25, "Gamma under backstepping as a multiple of "
            "K (1/s); not given, kept below K", log=True),
    Unknown("bs_hold", assumed="ramp", choices=("ramp", "step"), reason=_HOLD),
    Unknown("mpc_hold", assumed="ramp", choices=("ramp", "step"), reason=_HOLD),
)
BY_NAME = {u.name: u for u in UNKNOWNS}
_VECTOR = {"X_udot": ("vehicle.added_mass", 0), "Y_vdot": ("vehicle.added_mass", 1),
           "Z_wdot": ("vehicle.added_mass", 2), "N_rdot": ("vehicle.added_mass", 3),
           "X_u": ("vehicle.linear_damping", 0), "Y_v": ("vehicle.linear_damping", 1),
           "Z_w": ("vehicle.linear_damping", 2), "N_r": ("vehicle.linear_damping", 3),
           "X_uu": ("vehicle.quadratic_damping", 0), "Y_vv": ("vehicle.quadratic_damping", 1),
           "Z_ww": ("vehicle.quadratic_damping", 2), "N_rr": ("vehicle.quadratic_damping", 3)}


def assumed_values(names: Iterable[str] | None = None) -> Values:
    """Today's assumptions (the presets' values) of the named unknowns (default: all)."""
    return {n: BY_NAME[n].assumed for n in (names or BY_NAME)}


def _masses(base: cfgmod.RunConfig, v: Values) -> list[float]:
    """M per DOF (rigid body plus added mass) of the vehicle the unknowns ``v`` describe."""
    rigid = (base.vehicle.mass,) * 3 + (base.vehicle.iz,)
    return [r - float(v[n]) for r, n in zip(rigid, ("X_udot", "Y_vdot", "Z_wdot", "N_rdot"),
                                            strict=True)]


def _inner(lam: float, k: Sequence[float], gamma_ratio: float) -> dict[str, Any]:
    k = [round(x, 12) for x in k]
    return {"smc.lam": [round(lam, 12)] * 4, "smc.k": k,
            "smc.gamma": [round(gamma_ratio * x, 12) for x in k]}


def _common(base: cfgmod.RunConfig, values: Values) -> dict[str, Any]:
    """The dotted-path values of the MPC-SMC run (and of the vehicle under every controller).
    Its inner loop keeps the assumed Lambda = 1, K = M, Gamma = M / 4 per DOF with the fitted
    M: under MPC-SMC the inner loop's gains barely move the tables (a factor of 2 either way
    changes no entry by 0.01; the command's feed-forward does the work), so they are not
    fitted."""
    v = assumed_values() | values
    out: dict[str, Any] = {f"{path}[{i}]": float(v[name]) for name, (path, i) in _VECTOR.items()}
    out |= {f"thrusters.{n}": float(v[n]) for n in ("alpha_deg", "lx", "ly")}
    out["backstepping.k"] = [float(v["bs_k"])] * 3
    out["smc.command_hold"] = v["mpc_hold"]
    return out | _inner(1.0, _masses(base, v), 0.25)


def _backstepping_smc(base: cfgmod.RunConfig, values: Values) -> dict[str, Any]:
    """The inner loop under backstepping: Lambda, K = ratio * M per DOF (surge and sway one
    ratio, heave and yaw their own) and Gamma = ratio * K, and its command hold."""
    v = assumed_values() | values
    ratios = [float(v["bs_k_ratio"])] * 2 + [float(v["bs_kz_ratio"]), float(v["bs_kr_ratio"])]
    k = [r * m for r, m in zip(ratios, _masses(base, v), strict=True)]
    return _inner(float(v["bs_lam"]), k, float(v["bs_gamma_ratio"])) | {
        "smc.command_hold": v["bs_hold"]}


def apply(base: cfgmod.RunConfig, values: Values, controller: str) -> cfgmod.RunConfig:
    """The config a run of ``controller`` uses with the unknowns ``values`` written into
    ``base`` (unknowns not in ``values`` keep the assumed value); equal to
    ``for_controller(calibrated(base, values), controller)``."""
    out = _common(base, values) | {"controller": controller}
    if controller == "backstepping":
        out |= _backstepping_smc(base, values)
    return cfgmod.with_values(base, out)


def calibrated(base: cfgmod.RunConfig, values: Values) -> cfgmod.RunConfig:
    """``base`` with the unknowns written in for every controller: vehicle, thrusters and the
    MPC-SMC's hold directly, the backstepping's inner loop as its ``controller_overrides``."""
    overrides = [f"backstepping:{k}={json.dumps(x)}"
                 for k, x in _backstepping_smc(base, values).items()]
    return cfgmod.with_values(base, _common(base, values) | {"controller_overrides": overrides})


def values_of(cfg: cfgmod.RunConfig) -> Values:
    """The unknowns a calibrated preset holds, read back from its fields, so that a stored
    fit can be profiled or compared without refitting."""
    bs = cfgmod.for_controller(cfg, "backstepping")
    v: Values = {n: getattr(cfg.vehicle, path.split(".")[1])[i] for n, (path, i) in
                 _VECTOR.items()}
    mass = _masses(cfg, v)
    v |= {n: getattr(cfg.thrusters, n) for n in ("alpha_deg", "lx", "ly")}
    v |= {"bs_k": cfg.backstepping.k[0], "bs_lam": bs.smc.lam[0],
          "bs_k_ratio": bs.smc.k[0] / mass[0], "bs_kz_ratio": bs.smc.k[2] / mass[2],
          "bs_kr_ratio": bs.smc.k[3] / mass[3],
          "bs_gamma_ratio": bs.smc.gamma[0] / bs.smc.k[0] if bs.smc.k[0] else 0.0,
          "bs_hold": bs.smc.command_hold, "mpc_hold": cfg.smc.command_hold}
    return v


def grid(u: Unknown, n: int) -> tuple[float | str, ...]:
    if u.choices:
        return u.choices
    if u.log:
        return tuple(u.lo * (u.hi / u.lo) ** (i / (n - 1)) for i in range(n))
    return tuple(u.lo + (u.hi - u.lo) * i / (n - 1) for i in range(n))
