"""What recording a run costs: ``python -m benchmarks.recording [--quick]``.

For each preset, in one process and interleaved (A, B, A, B, ...), the headless run
(``Simulation.run`` and the metrics, what ``python -m uuv_dash run`` does) and the same run
recorded to MCAP as ``run --record`` does it (the run, then ``record_run`` into a file).
Times are this process's CPU time (``time.process_time``: on a shared machine the wall clock
also counts the other processes), the median of the repetitions; the ratio is the recorded
run's time over the plain one's. Also the file size per simulated minute, with and without
the measured solver times; and the command end to end (``run spiral`` against ``run spiral
--record``, wall time, interleaved). Results go to ``benchmarks/recording_results.json``.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from benchmarks.common import ROOT, machine_info, preset
from uuv_dash.metrics import json_safe, metrics
from uuv_dash.recording.writer import record_run
from uuv_dash.sim import Simulation

PRESETS = ("spiral", "polyline", "lawnmower")
OUT = ROOT / "benchmarks" / "recording_results.json"


def _run(name: str, record_to: Path | None, timings: bool = True) -> float:
    cfg = preset(name)
    start = time.process_time()
    records = Simulation(cfg).run()
    m = json_safe(metrics(records, cfg))
    if record_to is not None:
        record_run(record_to, cfg, records, m, timings=timings)
    return time.process_time() - start


def _cli(args: list[str]) -> float:
    start = time.perf_counter()
    subprocess.run([sys.executable, "-m", "uuv_dash", *args], cwd=ROOT, check=True,
                   capture_output=True)
    return time.perf_counter() - start


def measure_cli(reps: int) -> dict[str, Any]:
    """``python -m uuv_dash run spiral`` against the same with ``--record``, end to end (wall
    time, interleaved): what a user waits for."""
    with tempfile.TemporaryDirectory() as tmp:
        rec = ["--record", str(Path(tmp) / "run.mcap")]
        _cli(["run", "spiral", *rec])
        plain, recorded = [], []
        for _ in range(reps):
            plain.append(_cli(["run", "spiral"]))
            recorded.append(_cli(["run", "spiral", *rec]))
    p, r = statistics.median(plain), statistics.median(recorded)
    return {"command": "run spiral", "reps": reps, "run_wall_s": p, "recorded_wall_s": r,
            "ratio": r / p, "overhead_pct": 100.0 * (r / p - 1.0)}


def measure(reps: int) -> list[dict[str, Any]]:
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        target = Path(tmp) / "run.mcap"
        for name in PRESETS:
            _run(name, target)  # warm: kernels loaded, caches filled
            plain, recorded = [], []
            for _ in range(reps):
                plain.append(_run(name, None))
                recorded.append(_run(name, target))
            duration = preset(name).sim.duration
            size = target.stat().st_size
            _run(name, target, timings=False)
            size_repro = target.stat().st_size
            p, r = statistics.median(plain), statistics.median(recorded)
            rows.append({"preset": name, "simulated_s": duration, "reps": reps,
                         "run_cpu_s": p, "recorded_cpu_s": r, "ratio": r / p,
                         "overhead_pct": 100.0 * (r / p - 1.0),
                         "mb_per_sim_min": size / 1e6 * 60.0 / duration,
                         "mb_per_sim_min_reproducible": size_repro / 1e6 * 60.0 / duration})
    return rows


def table(rows: list[dict[str, Any]]) -> str:
    lines = ["| preset | simulated | run (CPU s) | run + record (CPU s) | cost of recording "
             "| MB per simulated min | (reproducible) |", "|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['preset']} | {r['simulated_s']:.0f} s | {r['run_cpu_s']:.3f} | "
                     f"{r['recorded_cpu_s']:.3f} | {r['overhead_pct']:+.0f} % | "
                     f"{r['mb_per_sim_min']:.2f} | {r['mb_per_sim_min_reproducible']:.2f} |")
    return "\n".join(lines)


def cli_table(row: dict[str, Any]) -> str:
    return ("| command | run (wall s) | run --record (wall s) | cost of recording |\n"
            "|---|---|---|---|\n"
            f"| `python -m uuv_dash {row['command']}` | {row['run_wall_s']:.2f} | "
            f"{row['recorded_wall_s']:.2f} | {row['overhead_pct']:+.0f} % |")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.recording")
    parser.add_argument("--quick", action="store_true", help="one repetition (smoke test)")
    parser.add_argument("--out", default=str(OUT))
    args = parser.parse_args(argv)
    reps = 1 if args.quick else 7
    rows = measure(reps)
    cli = measure_cli(reps)
    print(table(rows))
    print()
    print(cli_table(cli))
    Path(args.out).write_text(json.dumps({"machine": machine_info(), "rows": rows,
                                          "cli": cli}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
