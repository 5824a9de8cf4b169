"""Golden digests of whole runs' records and metrics, to hold the simulator to its numbers.

Every shipped preset (and the calibrated ones) with every built-in controller, plus runs that
the presets do not cover: measurement noise, the qp allocation, a run cut short by divergence
(finite blow-up and a non-finite one), and scripted live config changes at step boundaries as
the dashboard's runner makes them (a hot gain change, a rebuild of the period T, a new
reference, a restart). Per run: one SHA-256 per record field over all the records (so a
mismatch names the field), the record count, the final status and the metrics' JSON.

The wall-clock fields (``solve_time_s``, ``step_time_s``, the metrics' ``solve_time_ms``) are
left out: they are the only numbers of a run that are not a function of its config.

The file ``tests/data/records_golden.json`` was written by the code before the records moved
into preallocated arrays (``8542589``), from a checkout of it:
``PYTHONPATH=<old checkout> python tests/records_golden.py --write tests/data/records_golden.json``;
``tests/test_records_golden.py`` reruns every stored config with this tree and compares.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import sys
from collections.abc import Iterator
from typing import Any

import numpy as np

from uuv_dash import config
from uuv_dash.metrics import json_safe, metrics
from uuv_dash.presets import CALIBRATED_DIR, load_preset, preset_names
from uuv_dash.sim import Simulation

CONTROLLERS = ("mpc-smc", "backstepping", "pid")
WALL_CLOCK = ("solve_time_s", "step_time_s")


def _bytes(value: Any) -> bytes:
    if value is None:
        return b"None"
    if isinstance(value, str):
        return value.encode()
    if isinstance(value, bool | int | float | np.bool_ | np.integer | np.floating):
        return repr(type(value).__name__).encode() + repr(float(value)).encode()
    a = np.asarray(value)
    return f"{a.dtype.str}{a.shape}".encode() + np.ascontiguousarray(a).tobytes()


def digest(records: list[Any], cfg: config.RunConfig, controller: str | None) -> dict[str, Any]:
    """The golden entry of one run: per-field digests, count, last status, metrics."""
    names = [f.name for f in dataclasses.fields(records[0]) if f.name not in WALL_CLOCK] \
        if records else []
    fields = {}
    for name in names:
        h = hashlib.sha256()
        for r in records:
            h.update(_bytes(getattr(r, name)))
            h.update(b"|")
        fields[name] = h.hexdigest()[:32]
    m = json_safe(metrics(records, cfg, controller)) if records else None
    if m is not None:
        m.pop("solve_time_ms", None)
    return {"n": len(records), "status": records[-1].status if records else None,
            "fields": fields, "metrics": m}


def _stepped(sim: Simulation, n: int) -> list[Any]:
    out = []
    for _ in range(n):
        if sim.diverged or sim.done:
            break
        out.append(sim.step())
    return out


def _live(cfg: config.RunConfig, controller: str) -> list[Any]:
    """The dashboard's kind of run: step by step, with changes applied between steps."""
    base = config.with_values(cfg, {"controller": controller})
    sim = Simulation(base)
    recs = _stepped(sim, 25)
    changes: list[dict[str, Any]] = [
        {"smc.k": [60.0, 80.0, 100.0, 7.0], "backstepping.k": [8.0, 8.0, 8.0],
         "pid.kp": [150.0, 150.0, 150.0, 15.0]},                       # hot
        {"mpc.sample_time": 0.05},                                      # rebuild: new T
        {"mpc.np": 14, "mpc.nc": 4},                                    # the MPC's horizon
        {"reference.radius": 1.5},                                      # a new reference
        {"disturbance.noise_eta_std": [0.01, 0.01, 0.0, 0.005], "sim.seed": 3},
        {"sim.inner_dt": 0.005},                                        # n_inner changes
    ]
    for values in changes:
        current = sim.cfg
        try:
            new = config.with_values(current, values)
        except config.ConfigError:
            continue
        sim.set_config(new)
        recs += _stepped(sim, 17)
    sim.reset()  # the dashboard's Reset
    recs += _stepped(sim, 9)
    sim.set_config(config.with_values(sim.cfg, {"initial_state.eta": [0.5, 0.0, 0.0, 0.1]}))
    recs += _stepped(sim, 9)
    return recs


def scenarios() -> Iterator[tuple[str, config.RunConfig, str, str]]:
    """(name, config, controller, kind) of every golden run; kind "run" (``Simulation.run``)
    or "live" (:func:`_live`)."""
    presets = [(name, load_preset(name)) for name in preset_names()]
    presets += [(f"calibrated/{name}", load_preset(str(CALIBRATED_DIR / f"{name}.json")))
                for name in preset_names(CALIBRATED_DIR)]
    for name, cfg in presets:
        for ctl in CONTROLLERS:
            yield f"{name}/{ctl}", cfg, ctl, "run"
    spiral = load_preset("spiral")
    extra = {
        "noise": {"disturbance.noise_eta_std": [0.02, 0.01, 0.0, 0.01],
                  "disturbance.noise_nu_std": [0.01, 0.0, 0.01, 0.0], "sim.seed": 11,
                  "sim.duration": 10.0},
        "noise-eta-only": {"disturbance.noise_eta_std": [0.02, 0.01, 0.0, 0.01],
                           "sim.duration": 6.0},
        "qp-allocation": {"thrusters.allocation": "qp", "sim.duration": 4.0},
        "scaled-allocation": {"thrusters.allocation": "scaled", "sim.duration": 6.0},
        "blow-up": {"pid.kp": [1e4] * 4, "thrusters.saturate": False, "sim.inner_dt": 0.1,
                    "sim.duration": 3.0},
        "blow-up-smc": {"smc.k": [1e7, 1e7, 1e7, 1e7], "thrusters.saturate": False,
                        "sim.inner_dt": 0.05, "sim.duration": 3.0},
        "held-no-feedforward": {"smc.command_hold": "step", "smc.feedforward": False,
                                "sim.duration": 8.0},
    }
    for name, values in extra.items():
        cfg = config.with_values(spiral, values)
        for ctl in CONTROLLERS:
            yield f"{name}/{ctl}", cfg, ctl, "run"
    for base in ("spiral", "polyline", "falcon-6dof-spiral"):
        cfg = load_preset(base)
        for ctl in CONTROLLERS:
            yield f"live/{base}/{ctl}", cfg, ctl, "live"


def run(cfg: config.RunConfig, controller: str, kind: str) -> dict[str, Any]:
    """The golden entry of one scenario (a run that raises is recorded by its error)."""
    with np.errstate(all="ignore"):
        try:
            if kind == "live":
                records = _live(cfg, controller)
                cfg = config.with_values(cfg, {"controller": controller})
            else:
                records = Simulation(cfg, controller).run()
        except Exception as err:  # a refused run is golden too
            return {"error": f"{type(err).__name__}: {err}"}
        return digest(records, cfg, controller)


def machine() -> str:
    """A digest of the machine's rounding where the runs depend on it: OpenBLAS's kernels
    (numpy's matrix products: fused multiply-adds or not, their order), numpy's vectorised
    sin and cos, and PIQP's build for the CPU. The golden digests hold on a machine with the
    same; on another, its runs' last bits may differ from this machine's for old code and new
    alike, and the test skips."""
    import piqp

    rng = np.random.default_rng(7)
    h = hashlib.sha256()
    a, x = rng.normal(size=(4, 4)), rng.normal(size=(64, 4))
    h.update((a.T @ x.T).tobytes() + (x @ a).tobytes() + np.dot(x, x.T).tobytes())
    t = rng.normal(size=64) * 10
    h.update(np.sin(t).tobytes() + np.cos(t).tobytes())
    p = rng.normal(size=(6, 6))
    solver = piqp.DenseSolver()
    solver.setup(P=p @ p.T + np.eye(6), c=rng.normal(size=6), G=np.eye(6), h_l=-np.ones(6),
                 h_u=np.ones(6))
    solver.solve()
    h.update(np.asarray(solver.result.x).tobytes())
    return h.hexdigest()[:32]


def compute() -> dict[str, Any]:
    """Every scenario's entry: its config (JSON), controller, kind and :func:`run`'s digests.
    The test reruns the stored configs, so a preset retuned since leaves the golden as it is."""
    return {name: {"config": config.dumps(cfg), "controller": ctl, "kind": kind,
                   **run(cfg, ctl, kind)} for name, cfg, ctl, kind in scenarios()}


if __name__ == "__main__":
    if len(sys.argv) != 3 or sys.argv[1] != "--write":
        sys.exit("usage: python tests/records_golden.py --write PATH")
    with open(sys.argv[2], "w") as fh:
        json.dump({"_machine": machine(), **compute()}, fh, indent=1, sort_keys=True)
        fh.write("\n")
