"""``python -m benchmarks.before_after OLD_TREE [--rounds N] [--full]``: the MPC step, the closed
loop and sweep throughput of another checkout (``OLD_TREE``: a detached worktree of an earlier
commit, ``git worktree add --detach ../old COMMIT``) and of this one, in one run.

Each round runs ``python -m benchmarks --tables mpc_step,closed_loop,sweep`` (``--quick``
unless ``--full``) in the old tree, then in this one, each in a fresh process that imports its
own tree's ``uuv_dash``; a noisy spell of the shared machine then falls on both. Per row the
median over the rounds of each side is printed with the rounds' range, and after / before
(for a time or a ratio to the bare solve, below 1 is faster now; for a rate or a throughput,
above 1).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

from benchmarks.common import ROOT

TABLES = "mpc_step,closed_loop,sweep"


def _run(tree: Path, out: Path, quick: bool) -> dict[str, Any]:
    env = {**os.environ, "PYTHONPATH": str(tree)}
    where = subprocess.run([sys.executable, "-c", "import uuv_dash; print(uuv_dash.__file__)"],
                           cwd=tree, env=env, capture_output=True, text=True, check=True)
    if not Path(where.stdout.strip()).resolve().is_relative_to(tree.resolve()):
        raise SystemExit(f"{tree}: imports uuv_dash from {where.stdout.strip()}")
    cmd = [sys.executable, "-m", "benchmarks", "--tables", TABLES, "--out", str(out)]
    subprocess.run(cmd + (["--quick"] if quick else []), cwd=tree, env=env, check=True,
                   stdout=subprocess.DEVNULL)
    return json.loads(out.read_text(encoding="utf-8"))


def rows(results: dict[str, Any]) -> dict[str, float]:
    """Row label -> the number compared. The steadier figures on a shared machine: the MPC
    step against its bare PIQP solve in the same process, and the closed loop's real-time
    factor on CPU time; the sweep's throughput is wall-clock (its workers are processes)."""
    out: dict[str, float] = {}
    for r in results.get("mpc_step", []):
        size = f"(Np, Nc) = ({r['np']}, {r['nc']})"
        out[f"MPC step, median, {size}, us"] = 1e3 * r["step_median_ms"]
        out[f"MPC step / bare PIQP solve, median, {size}"] = r["ratio_median"]
    for r in results.get("closed_loop", []):
        out[f"closed loop, {r['preset']} {r['controller']}, real-time factor on CPU time"] = (
            r["rtf_cpu_median"])
    for r in results.get("sweep", []):
        out[f"sweep, {r['engine']} x{r['workers']}, runs/s"] = r["throughput_median"]
    return out


def _spread(values: list[float]) -> str:
    """The rounds' range, so that a reader sees the noise beside the median."""
    return f"({min(values):.4g}-{max(values):.4g})" if len(values) > 1 else ""


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.before_after")
    parser.add_argument("old", type=Path, help="the other checkout (the 'before')")
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--full", action="store_true", help="full counts (long), not --quick")
    args = parser.parse_args(argv)
    sides: dict[str, list[dict[str, float]]] = {"old": [], "new": []}
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(args.rounds):
            for side, tree in (("old", args.old), ("new", ROOT)):
                print(f"round {i + 1}: {side} ({tree})", file=sys.stderr, flush=True)
                sides[side].append(rows(_run(tree, Path(tmp) / f"{side}{i}.json",
                                             not args.full)))
    print("| row | before | after | after / before |\n|---|---|---|---|")
    for label in sides["new"][0]:
        old = [r[label] for r in sides["old"] if label in r]
        new = [r[label] for r in sides["new"]]
        if not old:
            continue
        a, b = statistics.median(old), statistics.median(new)
        print(f"| {label} | {a:.4g} {_spread(old)} | {b:.4g} {_spread(new)} | {b / a:.2f} |")
    print(f"\n{args.rounds} rounds, {'full' if args.full else '--quick'} counts; load average "
          f"{' '.join(f'{x:.1f}' for x in os.getloadavg())} at the end")
    return 0


if __name__ == "__main__":
    sys.exit(main())
