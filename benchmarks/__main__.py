"""``python -m benchmarks [--quick] [--out PATH] [--tables NAMES] [--show RESULTS]``, run from
the repository root: measures, prints Markdown tables, writes the results as JSON.
``--tables plot_stream`` runs only the live-plot measurement in Chromium."""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

# Single-threaded BLAS, as every entry point: importing uuv_dash sets it (an explicit setting
# wins). The dashboard child processes get the caller's own value, read before that.
CALLER_BLAS_THREADS = os.environ.get("OPENBLAS_NUM_THREADS")
import uuv_dash  # noqa: E402, F401  (first: it sets OPENBLAS_NUM_THREADS before numpy loads)

# isort: split

# (after the environment is set: these import numpy)
import numpy as np  # noqa: E402

from benchmarks import (  # noqa: E402
    allocation,
    closed_loop,
    mpc_step,
    peers,
    plot_stream,
    runner_cpu,
    scenarios,
    step_split,
    sweep,
    vehicles,
)
from benchmarks.common import PRESETS, ROOT, machine_info, record_mpc_calls, table  # noqa: E402
from benchmarks.preview import STAGES as PREVIEW_STAGES  # noqa: E402

TABLES = ("mpc_step", "peers", "closed_loop", "allocation", "dashboard_runner", "sweep",
          "scenarios", "vehicles", "plot_stream", "preview_page")
"""Selectable with --tables; mpc_step also gives mpc_step_split, the step's stages."""
BROWSER_TABLES = ("plot_stream", "preview_page")
"""Left out of ``--quick`` unless named in --tables: they start Chromium."""
DEFAULT_OUT = ROOT / "benchmarks" / "results.json"


def _settings(quick: bool) -> dict[str, Any]:
    """Repetition counts: ``quick`` only checks that everything runs (CI), it proves nothing."""
    if quick:
        return {"call_stride": 15, "step_reps": 2, "peer_reps": 1, "closed_loop_reps": 1,
                "runner_window_s": 2.0, "runner_warmup_s": 0.5, "runner_presets": ["spiral"],
                "plot_window_s": 3.0, "plot_warmup_s": 1.0, "plot_reps": 1, "plot_pages": [1],
                "sweep_runs": 4, "sweep_reps": 1, "preview_samples": 3, "vehicle_reps": 1,
                "vehicle_sweep_runs": 2}
    return {"call_stride": 1, "step_reps": 5, "peer_reps": 1, "closed_loop_reps": 5,
            "runner_window_s": 15.0, "runner_warmup_s": 2.0, "runner_presets": list(PRESETS),
            "plot_window_s": 15.0, "plot_warmup_s": 5.0, "plot_reps": 2, "plot_pages": [1, 2],
            "sweep_runs": 16, "sweep_reps": 5, "preview_samples": 12, "vehicle_reps": 5,
            "vehicle_sweep_runs": 16}


def _log(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


def targets(results: dict[str, Any]) -> list[dict[str, Any]]:
    """The goals of the performance work, each with the measured value and whether it holds
    (None when its table was not run or its peer was skipped)."""
    out: list[dict[str, Any]] = []

    def add(name: str, value: float | None, op: str, threshold: float) -> None:
        met = None if value is None else (value <= threshold if op == "<=" else
                                          value >= threshold if op == ">=" else value < threshold)
        out.append({"target": name, "value": value, "op": op, "threshold": threshold,
                    "met": met})

    step = {(r["np"], r["nc"]): r for r in results.get("mpc_step", [])}
    paper = step.get((10, 5))
    add("MPC step / bare PIQP solve, median, (Np, Nc) = (10, 5)",
        paper["ratio_median"] if paper else None, "<=", 1.5)

    def peer_ratio(names: tuple[str, ...], key: str = "ratio_to_our_step") -> float | None:
        # Several formulations of one tool: the fastest is the fair one to compare with.
        ratios = [r[key] for r in results.get("peers", [])
                  if r["peer"] in names and (r["np"], r["nc"]) == (10, 5)
                  and r.get("status") == "solved"]
        return min(ratios) if ratios else None

    add("cvxpy + OSQP / our MPC step, median, (10, 5)",
        peer_ratio((peers.CvxpyOsqp.name,)), ">=", 15.0)
    add("CasADi + IPOPT (faster of nlpsol, qpsol) / our MPC step, median, (10, 5)",
        peer_ratio((peers.CasadiNlpsolIpopt.name, peers.CasadiQpsolIpopt.name)), ">=", 30.0)
    # Not a goal but its ceiling: no step that includes a PIQP solve can beat the bare solve.
    add("(ceiling) CasADi + IPOPT / bare PIQP solve, median, (10, 5)",
        peer_ratio((peers.CasadiNlpsolIpopt.name, peers.CasadiQpsolIpopt.name),
                   "ratio_to_bare_piqp"), ">=", 30.0)
    rtf = [r["rtf_median"] for r in results.get("closed_loop", [])
           if r["controller"] == "mpc-smc"]
    add("mpc-smc real-time factor, worst preset", min(rtf) if rtf else None, ">=", 300.0)
    cpu = [r["cpu_fraction"] for r in results.get("dashboard_runner", [])
           if r["kind"] == "runner" and r.get("status") == "measured"]
    add("dashboard runner at x1, CPU fraction of one core, worst preset",
        max(cpu) if cpu else None, "<", 0.25)
    sweep_ratios = sweep.ratios(results.get("sweep", []))
    add("sweep throughput, local pool 2 workers / 1 worker (spiral)",
        sweep_ratios["local2_over_local1"], ">=", 1.7)
    add("sweep throughput, dask 2 workers / local pool 2 workers (spiral)",
        sweep_ratios["dask2_over_local2"], ">=", 0.9)

    add("closed loop, 6-DOF / 4-DOF plant speed on CPU time (FALCON spiral, mpc-smc)",
        vehicles.six_over_four(results.get("vehicles", [])), ">=", 0.5)

    def plots(path: str, pages: int, key: str) -> float | None:
        got = [r[key] for r in results.get("plot_stream", []) if r["path"] == path
               and r["pages"] == pages and r.get("status") == "measured"]
        return float(np.median(got)) if got else None

    add("live plots (uplot), redraws/s of the slowest chart, 1 page",
        plots("uplot", 1, "redraws_min"), ">=", 20.0)
    add("live plots (uplot), redraws/s of the slowest chart, 2 pages",
        plots("uplot", 2, "redraws_min"), ">=", 10.0)
    ratio = next((r["browsers_cpu_ratio"] for r in results.get("plot_stream_ratios", [])
                  if r["pages"] == 1), None)
    add("browsers' CPU with 1 page, uplot / stream (plotly), same run", ratio, "<=", 0.5)
    add("dashboard server at x1 with 2 pages (uplot), CPU fraction of one core",
        plots("uplot", 2, "server_cpu"), "<", 0.25)
    page = {r["plot path"]: r for r in results.get("preview_page", [])
            if r.get("status") == "measured"}
    uplot = page.get("uplot")
    add("edit -> preview in the page (uplot), p50 s (goal on a quiet machine)",
        uplot["p50 (ms)"] / 1e3 if uplot else None, "<=", 1.0)
    add("edit -> preview in the page (uplot), p95 s (goal on a quiet machine)",
        uplot["p95 (ms)"] / 1e3 if uplot else None, "<=", 1.5)
    return out


PREVIEW_PAGE_COLUMNS = [(k, k) for k in (
    "plot path", "preset", "samples", "p50 (ms)", "p95 (ms)", "max (ms)",
    *(f"{stage} p50 (ms)" for stage in PREVIEW_STAGES),
    "load (1 min) before", "load (1 min) after", "status")]

TARGET_COLUMNS = [("target", "target"), ("value", "measured"), ("op", ""),
                  ("threshold", "goal"), ("met", "met")]


def report(results: dict[str, Any]) -> str:
    """Every table of a results document, as Markdown (what the run prints, and --show)."""
    m = results["machine"]
    v = m["versions"]
    head = [f"Machine: {m['cpu_model']}, {m['logical_cores']} logical cores, load average "
            f"{m['load_average_at_start']} at the start; Python {m['python']}, numpy "
            f"{v['numpy']}, PIQP {v['piqp']}, cvxpy {v['cvxpy']}, OSQP {v['osqp']}, CasADi "
            f"{v['casadi']}; OPENBLAS_NUM_THREADS={results['settings']['openblas_num_threads']};"
            f" {m['date']}" + (" (--quick: counts too small to mean anything)"
                               if results["quick"] else ""), ""]
    parts = ["\n".join(head)]
    sections = [("mpc_step", "MPC step vs PIQP's bare update + solve", mpc_step.COLUMNS),
                ("mpc_step_split", "Where the MPC step's time goes, (Np, Nc) = (10, 5)",
                 step_split.COLUMNS),
                ("peers", "Peers on the same QP sequence", peers.COLUMNS),
                ("closed_loop", "Closed loop, headless", closed_loop.COLUMNS),
                ("closed_loop_split", "Where a closed-loop run's time goes (spiral, mpc-smc)",
                 closed_loop.SPLIT_COLUMNS),
                ("allocation", "Allocation methods, backstepping runs", allocation.COLUMNS),
                ("dashboard_runner", "Dashboard at real time, no browser", runner_cpu.COLUMNS),
                ("sweep", "Sweep engines on the spiral (whole runs)", sweep.COLUMNS),
                ("scenarios", "Robustness scenarios on the engines (perturbed spiral runs)",
                 scenarios.COLUMNS),
                ("vehicles", "Closed loop per vehicle and plant (spiral, mpc-smc)",
                 vehicles.COLUMNS),
                ("vehicles_sweep", "Sweep throughput per vehicle, local pool (spiral)",
                 vehicles.SWEEP_COLUMNS),
                ("plot_stream", "Live plots in Chromium, spiral at x1: plotly (stream) vs "
                 "uPlot (uplot)", plot_stream.COLUMNS),
                ("plot_stream_ratios", "Live plots: uplot / stream, same run",
                 plot_stream.RATIO_COLUMNS),
                ("preview_page", "Edit -> whole-run preview in the page (Chromium, spiral): "
                 "plotly vs uPlot live plots", PREVIEW_PAGE_COLUMNS),
                ("targets", "Targets", TARGET_COLUMNS)]
    for key, title, columns in sections:
        rows = results.get(key)
        if not rows:
            continue
        parts.append(table(title, columns, rows))
        skipped = [r for r in rows if r.get("status") == "skipped"]
        if skipped:
            parts.append("\n".join(f"- skipped: {_row_name(r)}: {r['reason']}"
                                   for r in skipped) + "\n")
    return "\n".join(parts)


def _row_name(row: dict[str, Any]) -> str:
    what = (row.get("peer") or row.get("kind") or row.get("engine") or row.get("stage")
            or row.get("path", ""))
    if "pages" in row:
        return f"{what}, {row['pages']} page(s)"
    where = f"({row['np']}, {row['nc']})" if "np" in row else row.get("preset", "")
    return f"{what} {where}".strip()


def run(chosen: list[str], quick: bool) -> dict[str, Any]:
    """Measure the ``chosen`` tables; the results document (see docs/performance.md)."""
    settings = _settings(quick)
    settings["openblas_num_threads"] = os.environ["OPENBLAS_NUM_THREADS"]
    results: dict[str, Any] = {"schema": 1, "quick": quick, "machine": machine_info(),
                               "settings": settings}
    started = time.perf_counter()
    if "mpc_step" in chosen or "peers" in chosen:
        _log("recording MPC calls from closed-loop runs of " + ", ".join(PRESETS))
        calls = record_mpc_calls()[:: settings["call_stride"]]
        settings["mpc_calls"] = len(calls)
        _log(f"mpc_step: {len(calls)} calls x {settings['step_reps']} repetitions per size")
        results["mpc_step"], cases = mpc_step.run(calls, settings["step_reps"])
        try:
            results["mpc_step_split"] = step_split.run(calls, settings["step_reps"])
        except AttributeError as err:  # the MPC's internals were renamed
            results["mpc_step_split"] = [{"stage": "-", "status": "skipped", "reason": str(err)}]
    if "peers" in chosen:
        _log("peers:")
        results["peers"] = peers.run(cases, settings["peer_reps"], log=_log)
    if "closed_loop" in chosen:
        _log(f"closed_loop: {settings['closed_loop_reps']} runs per preset and controller")
        results["closed_loop"] = closed_loop.run(settings["closed_loop_reps"])
        results["closed_loop_split"] = closed_loop.split(settings["closed_loop_reps"])
    if "allocation" in chosen:
        _log(f"allocation: {settings['closed_loop_reps']} runs per preset and method")
        results["allocation"] = allocation.run(settings["closed_loop_reps"])
    if "dashboard_runner" in chosen:
        _log(f"dashboard_runner: {settings['runner_window_s']:g} s windows at speed x1")
        results["dashboard_runner"] = runner_cpu.run(
            settings["runner_window_s"], settings["runner_warmup_s"],
            presets=settings["runner_presets"], blas_threads=CALLER_BLAS_THREADS)
    if "sweep" in chosen:
        _log(f"sweep: {settings['sweep_runs']} runs x {settings['sweep_reps']} per engine")
        results["sweep"] = sweep.run(settings["sweep_runs"], settings["sweep_reps"])
    if "scenarios" in chosen:
        _log(f"scenarios: {settings['sweep_runs']} runs x {settings['sweep_reps']} per engine")
        results["scenarios"] = scenarios.run(settings["sweep_runs"], settings["sweep_reps"])
    if "vehicles" in chosen:
        _log(f"vehicles: {settings['vehicle_reps']} runs per vehicle and plant, sweeps of "
             f"{settings['vehicle_sweep_runs']} runs")
        results["vehicles"] = vehicles.run(settings["vehicle_reps"])
        results["vehicles_sweep"] = vehicles.sweep(settings["vehicle_sweep_runs"],
                                                   settings["vehicle_reps"])
    if "plot_stream" in chosen:
        _log(f"plot_stream: {settings['plot_window_s']:g} s windows in Chromium, "
             f"{settings['plot_reps']} repetition(s)")
        results["plot_stream"] = plot_stream.run(
            settings["plot_window_s"], settings["plot_warmup_s"],
            pages=settings["plot_pages"], reps=settings["plot_reps"], log=_log)
        results["plot_stream_ratios"] = plot_stream.ratios(results["plot_stream"])
    if "preview_page" in chosen:
        from benchmarks.preview import page_latency

        _log(f"preview_page: {settings['preview_samples']} edits of R u per plot path")
        rows = []
        for path in ("stream", "uplot"):
            load = os.getloadavg()[0]
            try:
                row = page_latency("spiral", settings["preview_samples"], plot_path=path)
                rows.append({"plot path": path, **row, "status": "measured",
                             "load (1 min) before": load, "load (1 min) after":
                             os.getloadavg()[0]})
            except Exception as err:  # reported in the table; the other row still runs
                rows.append({"plot path": path, "status": "skipped",
                             "reason": f"{type(err).__name__}: {err}"})
        results["preview_page"] = rows
    results["targets"] = targets(results)
    results["elapsed_s"] = time.perf_counter() - started
    return results


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__)
    parser.add_argument("--quick", action="store_true",
                        help="small repetition counts: checks that it runs (CI), < 60 s")
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT,
                        help=f"where to write the JSON results (default: {DEFAULT_OUT})")
    parser.add_argument("--tables", default=None,
                        help=f"comma-separated subset of {', '.join(TABLES)} (default: all; "
                        f"with --quick all but {', '.join(BROWSER_TABLES)})")
    parser.add_argument("--show", type=Path, metavar="RESULTS",
                        help="print the tables of a results file instead of measuring")
    args = parser.parse_args(argv)
    if args.show is not None:
        print(report(json.loads(args.show.read_text(encoding="utf-8"))))
        return 0
    if args.tables is None:
        chosen = [t for t in TABLES if not (args.quick and t in BROWSER_TABLES)]
    else:
        chosen = [t.strip() for t in args.tables.split(",") if t.strip()]
    unknown = sorted(set(chosen) - set(TABLES))
    if unknown:
        parser.error(f"unknown table(s): {', '.join(unknown)}")
    results = run(chosen, args.quick)
    print(report(results))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(results, indent=1, allow_nan=False) + "\n", encoding="utf-8")
    _log(f"wrote {args.out} in {results['elapsed_s']:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
