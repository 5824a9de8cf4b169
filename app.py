"""Live-tuning dashboard: ``python app.py [--preset presets/spiral.json] [--port 8080]``.

Opens a browser page (http://127.0.0.1:8080 by default) with the FALCON tracking its reference
in 3D, live plots and every MPC/SMC/limit/plant setting as a widget.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

# Small QPs: a threaded BLAS only adds hand-off latency and, under load, millisecond stalls of
# the simulation thread (see docs/performance.md). Must be set before numpy is imported.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from uuv_dash import config
from uuv_dash.dashboard.runner import SPEEDS
from uuv_dash.dashboard.server import Dashboard

HERE = Path(__file__).resolve().parent


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default=None,
                        help="config JSON to start with (default: presets/spiral.json, or the "
                             "built-in defaults if that is missing)")
    parser.add_argument("--presets-dir", default=str(HERE / "presets"),
                        help="folder offered by the preset dropdown")
    parser.add_argument("--host", default="127.0.0.1", help="interface to bind (default: local)")
    parser.add_argument("--port", type=int, default=8080, help="port (0: any free port)")
    parser.add_argument("--compare", choices=config.CONTROLLERS, default=None,
                        help="start with a comparison controller running beside the main one")
    parser.add_argument("--speed", default="1", choices=[f"{s:g}" for s in SPEEDS] + ["max"],
                        help="real-time multiplier")
    parser.add_argument("--paused", action="store_true", help="start paused at t = 0")
    return parser.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    path = Path(args.preset) if args.preset else HERE / "presets" / "spiral.json"
    if args.preset is None and not path.exists():
        print(f"{path} not found: starting with the built-in defaults", file=sys.stderr)
        cfg, preset = config.RunConfig(), ""
    else:
        try:
            cfg = config.load(str(path))
        except config.ConfigError as err:
            print(f"error: {path}: {err}", file=sys.stderr)
            return 2
        preset = cfg.meta.preset or path.stem
    # The page is served at once; the simulation thread compiles (or loads) the kernels before
    # its first step, and the status says so meanwhile.
    print("preparing the numeric kernels: about 30 s once after an install, then cached",
          file=sys.stderr)
    dash = Dashboard(cfg, preset=preset, presets_dir=Path(args.presets_dir), host=args.host,
                     port=args.port, comparison=args.compare,
                     speed=None if args.speed == "max" else float(args.speed),
                     playing=not args.paused, compile_first=True)
    if args.port and dash.port != args.port:
        print(f"port {args.port} is busy: using {dash.port}", file=sys.stderr)
    dash.serve_forever()
    return 0


if __name__ == "__main__":
    sys.exit(main())
