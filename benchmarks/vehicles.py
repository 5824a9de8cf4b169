"""Any vehicle, either plant: closed-loop speed of the 6-DOF plant against the 4-DOF one, and
sweep throughput with the BlueROV2 Heavy against the FALCON.

``vehicles``: whole 30 s MPC-SMC spiral runs of each shipped vehicle on the 4-DOF and on the
6-DOF plant, the two plants of one vehicle differing in ``plant.model`` alone (and the BlueROV2
Heavy's roll and pitch hold, which only the 6-DOF plant has). Runs are interleaved repetition
by repetition; the ratio "6-DOF / 4-DOF" is the 4-DOF run's median CPU time over the 6-DOF
one's, both from this run: the share of the 4-DOF speed the truth model keeps.

``vehicles_sweep``: the same sweep (``runs`` configs, ``mpc.np`` and ``smc.k[0]`` varied) of
the FALCON's spiral and of ``bluerov2-heavy-spiral`` (eight thrusters, 6-DOF plant) on the
local pool with 1 and 2 workers, the four in turns, repetition by repetition.
"""

from __future__ import annotations

import gc
import time
from typing import Any

import numpy as np

from benchmarks.common import preset
from uuv_dash import config
from uuv_dash.config import RunConfig
from uuv_dash.sim import Simulation, compile_kernels
from uuv_dash.studies import batch

COLUMNS = [("vehicle", "vehicle"), ("plant", "plant"), ("thrusters", "thrusters"),
           ("reps", "reps"), ("wall_median_s", "wall median s"),
           ("rtf_cpu_median", "RTF on CPU time"), ("period_cpu_ms", "CPU ms per period"),
           ("six_over_four", "6-DOF / 4-DOF speed (CPU)")]
SWEEP_COLUMNS = [("vehicle", "vehicle"), ("preset", "preset"), ("workers", "workers"),
                 ("runs", "runs"), ("reps", "reps"), ("throughput_median", "runs/s (median)"),
                 ("run_ms", "run (ms, in worker)"),
                 ("vs_falcon", "vs FALCON, same workers"),
                 ("vs_one_worker", "vs 1 worker, same vehicle")]


def pairs() -> dict[tuple[str, str], RunConfig]:
    """(vehicle, plant) -> the spiral config run for it."""
    spiral = preset("spiral")
    rov6 = preset("bluerov2-heavy-spiral")
    rex4 = config.with_values(spiral, {"vehicle": {"name": "rexrov"}})
    return {
        ("falcon", "4dof"): spiral,
        ("falcon", "6dof"): config.with_values(spiral, {"plant.model": "6dof"}),
        ("bluerov2-heavy", "4dof"): config.with_values(
            rov6, {"plant": {"model": "4dof", "attitude_kp": [0.0, 0.0],
                             "attitude_kd": [0.0, 0.0]}}),
        ("bluerov2-heavy", "6dof"): rov6,
        ("rexrov", "4dof"): rex4,
        ("rexrov", "6dof"): config.with_values(rex4, {"plant.model": "6dof"}),
    }


def run(reps: int) -> list[dict[str, Any]]:
    """The ``vehicles`` table: one row per (vehicle, plant), ``reps`` whole runs each."""
    cfgs = pairs()
    compile_kernels()
    for cfg in cfgs.values():  # untimed: the 6-DOF kernels load on their first call
        Simulation(config.with_values(cfg, {"sim.duration": 0.2})).run()
    walls: dict[tuple[str, str], list[float]] = {k: [] for k in cfgs}
    cpus: dict[tuple[str, str], list[float]] = {k: [] for k in cfgs}
    periods: dict[tuple[str, str], int] = {}
    for _ in range(reps):
        for key, cfg in cfgs.items():
            sim = Simulation(cfg)
            gc.collect()
            t0, c0 = time.perf_counter(), time.process_time()
            records = sim.run()
            walls[key].append(time.perf_counter() - t0)
            cpus[key].append(time.process_time() - c0)
            periods[key] = len(records)
    rows = []
    for (vehicle, plant), cfg in cfgs.items():
        cpu = float(np.median(cpus[vehicle, plant]))
        four = float(np.median(cpus[vehicle, "4dof"]))
        rows.append({
            "vehicle": vehicle, "plant": plant, "thrusters": len(cfg.units), "reps": reps,
            "sim_s": cfg.sim.duration, "wall_median_s": float(np.median(walls[vehicle, plant])),
            "cpu_median_s": cpu, "rtf_cpu_median": cfg.sim.duration / cpu,
            "period_cpu_ms": 1e3 * cpu / periods[vehicle, plant],
            "six_over_four": four / cpu if plant == "6dof" else None,
        })
    return rows


def sweep_jobs(name: str, runs: int) -> list[batch.Job]:
    """``runs`` different configs of preset ``name`` at its full length (k[0] near its own)."""
    base = preset(name)
    k0 = base.smc.k[0]
    return [batch.Job(config.dumps(config.with_values(
        base, {"mpc.np": 6 + i % 10, "smc.k[0]": k0 * (0.8 + 0.02 * i)}))) for i in range(runs)]


SWEEP_PRESETS = {"falcon": "spiral", "bluerov2-heavy": "bluerov2-heavy-spiral"}


def sweep(runs: int, reps: int) -> list[dict[str, Any]]:
    """The ``vehicles_sweep`` table: one row per (vehicle, workers)."""
    todo = {v: sweep_jobs(p, runs) for v, p in SWEEP_PRESETS.items()}
    compile_kernels()
    engines = {w: batch.LocalEngine(w).start() for w in (1, 2)}
    walls: dict[tuple[str, int], list[float]] = {(v, w): [] for v in todo for w in engines}
    inner: dict[tuple[str, int], list[float]] = {k: [] for k in walls}
    try:
        for w, engine in engines.items():  # warm: workers loaded, both plants' kernels
            for jobs in todo.values():
                list(engine.imap(jobs[: 2 * w]))
        for _ in range(reps):
            for (vehicle, w) in walls:
                t0 = time.perf_counter()
                out = dict(engines[w].imap(todo[vehicle]))
                walls[vehicle, w].append(time.perf_counter() - t0)
                assert len(out) == runs and all(r["status"] != "error" for r in out.values())
                inner[vehicle, w].extend(r["wall_s"] for r in out.values())
    finally:
        for engine in engines.values():
            engine.close()
    tp = {k: runs / float(np.median(v)) for k, v in walls.items()}
    return [{"vehicle": vehicle, "preset": SWEEP_PRESETS[vehicle], "workers": w, "runs": runs,
             "reps": reps, "throughput_median": tp[vehicle, w],
             "run_ms": 1e3 * float(np.mean(inner[vehicle, w])),
             "vs_falcon": tp[vehicle, w] / tp["falcon", w],
             "vs_one_worker": tp[vehicle, w] / tp[vehicle, 1]}
            for (vehicle, w) in walls]


def six_over_four(rows: list[dict[str, Any]], vehicle: str = "falcon") -> float | None:
    """The 6-DOF / 4-DOF closed-loop speed of ``vehicle`` (None if not measured)."""
    got = [r["six_over_four"] for r in rows if r["vehicle"] == vehicle and r["plant"] == "6dof"]
    return got[0] if got else None
