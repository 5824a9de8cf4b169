"""Start the live-tuning dashboard: ``python -m uuv_dash dash [--preset NAME|FILE] [--port N]``.

Opens a browser page (http://127.0.0.1:8080 by default) with the FALCON tracking its reference
in 3D, live plots and every MPC/SMC/limit/plant setting as a widget. The command line's
``dash`` subcommand (``uuv_dash.cli``) parses the flags and calls :func:`run`; ``app.py`` in
the repository is a thin wrapper over the same.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from uuv_dash import config
from uuv_dash.dashboard.replay import ReplayData
from uuv_dash.dashboard.server import Dashboard
from uuv_dash.presets import PRESET_DIR, load_preset, preset_path
from uuv_dash.recording.reader import RecordingError

DEFAULT_PRESET = "spiral"


def run(args: argparse.Namespace) -> int:
    """Serve until interrupted; 2 (one line on stderr) for a bad preset."""
    name = args.preset or DEFAULT_PRESET
    try:
        cfg = load_preset(name)
    except config.ConfigError as err:
        print(f"error: {name}: {err}", file=sys.stderr)
        return 2
    preset = cfg.meta.preset or preset_path(name).stem
    replay = None
    if getattr(args, "replay", None):
        try:
            replay = ReplayData(args.replay)
        except (RecordingError, OSError) as err:
            print(f"error: --replay: {err}", file=sys.stderr)
            return 2
    # The page is served at once; the simulation thread compiles (or loads) the kernels before
    # its first step, and the status says so meanwhile.
    print("preparing the numeric kernels: about 30 s once after an install, then cached",
          file=sys.stderr, flush=True)
    presets_dir = Path(args.presets_dir) if args.presets_dir else PRESET_DIR
    dash = Dashboard(cfg, preset=preset, presets_dir=presets_dir, host=args.host,
                     port=args.port, comparison=args.compare,
                     speed=None if args.speed == "max" else float(args.speed),
                     playing=not args.paused, compile_first=True, replay=replay)
    if args.port and dash.port != args.port:
        print(f"port {args.port} is busy: using {dash.port}", file=sys.stderr)
    print(f"serving http://{args.host}:{dash.port}", file=sys.stderr, flush=True)
    dash.serve_forever()
    return 0
