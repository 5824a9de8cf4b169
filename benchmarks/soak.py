"""The dashboard soak by hand: ``python -m benchmarks.soak --minutes 15 [--clients 2]``.

Runs ``tests/test_soak.py``'s soak (the dashboard at maximum speed, headless Chromium pages
tuning at random) for as long as asked, prints a line of figures every 30 s, then the summary
and the verdict of the same checks as the long soak: the short soak's (threads and pages alive,
no page or render error, memory and threads flat, everything sent applied or refused with a
reason, checked edits running) and the step rate's, from calibration windows (the simulation
thread's CPU time per step late against early; steps per wall second are reported).
``--out FILE`` also writes the summary and every sample as JSON (for docs/reliability.md).
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _soak_module():  # type: ignore[no-untyped-def]
    if str(ROOT / "tests") not in sys.path:  # its helpers: support, pagewatch
        sys.path.insert(0, str(ROOT / "tests"))
    spec = importlib.util.spec_from_file_location("soak_test", ROOT / "tests" / "test_soak.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=15.0)
    parser.add_argument("--clients", type=int, default=2)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--rss-bound-mb", type=float, default=80.0)
    parser.add_argument("--out", type=Path, default=None, help="write the figures as JSON")
    args = parser.parse_args(argv)
    soak = _soak_module()
    result = soak.run_soak(args.minutes * 60.0, clients=args.clients, seed=args.seed,
                           log=lambda line: print(line, flush=True))
    summary = soak.summarize(result)
    print(json.dumps(summary, indent=2))
    if args.out is not None:
        doc = {"summary": summary, "samples": result["samples"],
               "calibrations": result["calibrations"]}
        args.out.write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
    try:
        soak.check(result, summary, rss_bound_mb=args.rss_bound_mb)
    except AssertionError as err:
        print(f"FAILED: {err}", file=sys.stderr)
        return 1
    print("OK: memory, threads and step rate are flat; every thread and page is alive")
    return 0


if __name__ == "__main__":
    sys.exit(main())
