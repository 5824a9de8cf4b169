"""``python -m benchmarks.run_cost OLD_TREE [--rounds N] [--out PATH]``: what one run costs,
before (``OLD_TREE``, a detached worktree of an earlier commit) and after (this tree), in turns.

Each round measures, in a fresh process per tree that imports that tree's ``uuv_dash`` (the
measuring code is this file in both, so both are measured alike):

* ``split``: where a whole spiral MPC-SMC run's time goes (the run and its metrics, what a
  sweep's run costs): the MPC step, the period kernel, the records' reference, the rest; the
  fastest of 5 runs, each part timed by wrapping it.
* ``rtf``: the real-time factor on CPU time (30 s simulated / CPU s of the run and its
  metrics, median of 7) of MPC-SMC, backstepping and PID on the spiral, runs interleaved.
* ``sweep``: a 96-run sweep on 2 workers (the spiral, ``smc.k[0]`` sampled), as a whole
  process (``python -m uuv_dash sweep ...``, from the shell's start to its exit) and steady (an
  engine started and warmed first, then the same 96 runs timed), for the local pool and Dask.

``--child`` is the per-tree measurement (run by the parent). The parent prints one table per
measure with both trees side by side (medians over the rounds, with their range).
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

RUNS = 96
SWEEP = ["sweep", "spiral", "--sample", "smc.k[0]=60:120", "--samples", str(RUNS),
         "--workers", "2", "--seed", "1"]


def _timed(fn: Any, into: list[float]) -> Any:
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        t0 = time.perf_counter()
        try:
            return fn(*args, **kwargs)
        finally:
            into.append(time.perf_counter() - t0)
    return wrapper


class _Wrap:
    def __init__(self, inner: Any, method: str, into: list[float]) -> None:
        self._inner, self._method, self._into = inner, method, into

    def __getattr__(self, name: str) -> Any:
        attr = getattr(self._inner, name)
        return _timed(attr, self._into) if name == self._method else attr


def split(cfg: Any, reps: int = 5) -> dict[str, float]:
    from uuv_dash import sim as sim_module
    from uuv_dash.metrics import metrics

    name_k = "period_row" if hasattr(sim_module, "period_row") else "period_kernel"
    kernel = getattr(sim_module, name_k)
    best: tuple[float, dict[str, float]] | None = None
    for _ in range(reps):
        sim = sim_module.Simulation(cfg, "mpc-smc")
        parts: dict[str, list[float]] = {"mpc": [], "kernel": [], "reference": []}
        sim.outer = _Wrap(sim.outer, "step", parts["mpc"])
        method = next(m for m in ("period_block", "at_period", "at") if hasattr(sim.reference, m))
        sim.reference = _Wrap(sim.reference, method, parts["reference"])
        setattr(sim_module, name_k, _timed(kernel, parts["kernel"]))
        gc.collect()
        try:
            t0 = time.perf_counter()
            metrics(sim.run(), cfg, "mpc-smc")
            total = time.perf_counter() - t0
        finally:
            setattr(sim_module, name_k, kernel)
        if best is None or total < best[0]:
            best = (total, {k: sum(v) for k, v in parts.items()})
    assert best is not None
    total, spent = best
    return {**spent, "rest": total - sum(spent.values()), "total": total}


def rtf(cfg: Any, reps: int = 7) -> dict[str, dict[str, float]]:
    from uuv_dash.metrics import metrics
    from uuv_dash.sim import Simulation

    cpu: dict[str, list[float]] = {c: [] for c in ("mpc-smc", "backstepping", "pid")}
    wall: dict[str, list[float]] = {c: [] for c in cpu}
    for _ in range(reps):
        for ctl in cpu:
            sim = Simulation(cfg, ctl)
            gc.collect()
            c0, w0 = time.process_time(), time.perf_counter()
            metrics(sim.run(), cfg, ctl)
            cpu[ctl].append(time.process_time() - c0)
            wall[ctl].append(time.perf_counter() - w0)
    d = cfg.sim.duration
    return {c: {"cpu_ms": 1e3 * statistics.median(cpu[c]),
                "rtf_cpu": d / statistics.median(cpu[c]),
                "rtf_wall": d / statistics.median(wall[c])} for c in cpu}


def sweep(tree: Path) -> dict[str, float]:
    from uuv_dash import config
    from uuv_dash.presets import load_preset
    from uuv_dash.studies import batch

    out: dict[str, float] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for engine in ("local", "dask"):
            cmd = [sys.executable, "-m", "uuv_dash", *SWEEP, "--json", f"{tmp}/s.json"]
            if engine == "dask":
                cmd += ["--engine", "dask"]
            t0 = time.perf_counter()
            subprocess.run(cmd, cwd=tree, check=True, stdout=subprocess.DEVNULL,
                           stderr=subprocess.DEVNULL)
            out[f"{engine}_whole_s"] = time.perf_counter() - t0
    base = load_preset("spiral")
    jobs = [batch.Job(config.dumps(config.with_values(base, {"smc.k[0]": 60.0 + 0.625 * i})))
            for i in range(RUNS)]
    for engine in ("local", "dask"):
        eng = batch.make_engine(engine, 2)
        try:
            list(eng.imap(jobs[:8]))  # started and warmed
            t0 = time.perf_counter()
            results = dict(eng.imap(jobs))
            out[f"{engine}_steady_s"] = time.perf_counter() - t0
            out[f"{engine}_run_ms"] = 1e3 * statistics.mean(r["wall_s"] for r in results.values())
        finally:
            eng.close()
    return out


def child(out: Path) -> None:
    import uuv_dash  # first: OPENBLAS_NUM_THREADS before numpy
    from uuv_dash.presets import load_preset
    from uuv_dash.sim import compile_kernels

    compile_kernels()
    cfg = load_preset("spiral")
    tree = Path(uuv_dash.__file__).resolve().parent.parent
    result = {"split": split(cfg), "rtf": rtf(cfg), "sweep": sweep(tree)}
    out.write_text(json.dumps(result), encoding="utf-8")


def _run(tree: Path, out: Path) -> dict[str, Any]:
    env = {**os.environ, "PYTHONPATH": str(tree)}
    subprocess.run([sys.executable, str(Path(__file__).resolve()), "--child", str(out)],
                   cwd=tree, env=env, check=True)
    return json.loads(out.read_text(encoding="utf-8"))


def _rows(r: dict[str, Any]) -> dict[str, float]:
    s, total = r["split"], r["split"]["total"]
    rows = {"split: MPC step, ms": 1e3 * s["mpc"], "split: period kernel, ms": 1e3 * s["kernel"],
            "split: records' reference, ms": 1e3 * s["reference"],
            "split: rest (noise, records, metrics), ms": 1e3 * s["rest"],
            "split: whole run + metrics, ms": 1e3 * total,
            "split: MPC step share": s["mpc"] / total}
    for ctl, v in r["rtf"].items():
        rows[f"RTF on CPU time, {ctl}"] = v["rtf_cpu"]
    rows["MPC-SMC CPU / backstepping CPU"] = (r["rtf"]["backstepping"]["rtf_cpu"]
                                              / r["rtf"]["mpc-smc"]["rtf_cpu"])
    sw = r["sweep"]
    for engine in ("local", "dask"):
        rows[f"sweep {engine} x2, whole process, runs/s"] = RUNS / sw[f"{engine}_whole_s"]
        rows[f"sweep {engine} x2, steady, runs/s"] = RUNS / sw[f"{engine}_steady_s"]
        rows[f"sweep {engine} x2, whole / steady"] = sw[f"{engine}_steady_s"] / sw[
            f"{engine}_whole_s"]
        rows[f"sweep {engine} x2, run in a worker, ms"] = sw[f"{engine}_run_ms"]
    rows["sweep, dask / local, steady"] = sw["local_steady_s"] / sw["dask_steady_s"]
    rows["sweep, dask / local, whole process"] = sw["local_whole_s"] / sw["dask_whole_s"]
    return rows


def _spread(values: list[float]) -> str:
    return f" ({min(values):.3g}-{max(values):.3g})" if len(values) > 1 else ""


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.run_cost")
    parser.add_argument("old", type=Path, nargs="?")
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--out", type=Path, help="the raw results of every round, as JSON")
    parser.add_argument("--child", type=Path, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child:
        child(args.child)
        return 0
    if args.old is None:
        parser.error("OLD_TREE is required")
    new = Path(__file__).resolve().parent.parent
    raw: dict[str, list[dict[str, Any]]] = {"old": [], "new": []}
    loads = [os.getloadavg()[0]]
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(args.rounds):
            for side, tree in (("old", args.old), ("new", new)) if i % 2 == 0 else (
                    ("new", new), ("old", args.old)):
                print(f"round {i + 1}: {side} ({tree})", file=sys.stderr, flush=True)
                raw[side].append(_run(tree, Path(tmp) / f"{side}{i}.json"))
                loads.append(os.getloadavg()[0])
    if args.out:
        args.out.write_text(json.dumps({"raw": raw, "load": loads}, indent=1), encoding="utf-8")
    print(f"load average (1 min) at the start and after each tree: "
          f"{', '.join(f'{x:.1f}' for x in loads)}\n")
    print("| row | before | after | after / before |\n|---|---|---|---|")
    old_rows, new_rows = [_rows(r) for r in raw["old"]], [_rows(r) for r in raw["new"]]
    for label in new_rows[0]:
        o, n = [r[label] for r in old_rows], [r[label] for r in new_rows]
        mo, mn = statistics.median(o), statistics.median(n)
        print(f"| {label} | {mo:.3g}{_spread(o)} | {mn:.3g}{_spread(n)} | {mn / mo:.2f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
