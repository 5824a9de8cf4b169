"""CPU used by the dashboard's simulation at real time (speed x1), no browser attached.

The run happens in a child process (``python -m benchmarks.runner_cpu --child ...``) so that
nothing of the benchmark itself is counted; the parent reads the child's CPU time (user +
system, all threads) with psutil over a window that starts after a warm-up, and asks the child
for its simulated time at both ends to show it kept real time.

Two kinds: ``runner`` is the :class:`~uuv_dash.dashboard.runner.SimRunner` alone (its
thread steps, records history and publishes snapshots); ``dashboard`` adds the viser server
and the render loop (scene, plots, status), still with no browser connected.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from typing import IO, Any

from benchmarks.common import PRESETS, ROOT, preset

KINDS = ("runner", "dashboard")


class _Child:
    """The child process and its one-line protocol ("t" -> simulated time, "stop")."""

    def __init__(self, cmd: list[str], err: IO[str], env: dict[str, str]) -> None:
        self.err = err  # a file, not a pipe: a pipe nobody reads could fill and stall the child
        self.proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, stderr=self.err, text=True,
                                     bufsize=1)

    def _send(self, line: str) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.write(line + "\n")
        self.proc.stdin.flush()

    def ask(self, question: str) -> str:
        """Send one line, return the child's one-line answer (fails with its stderr if it died)."""
        assert self.proc.stdout is not None
        self._send(question)
        line = self.proc.stdout.readline()
        if not line:
            self.proc.wait(10)
            self.err.seek(0)
            raise RuntimeError("the child exited: " + self.err.read()[-2000:])
        return line

    def sim_time(self) -> float:
        """The child's simulated time, s (the first answer also says it is ready)."""
        return float(self.ask("t"))

    def stop(self) -> None:
        self._send("stop")
        try:
            self.proc.wait(120)  # a starved machine takes long to stop a dashboard
        except subprocess.TimeoutExpired:
            self.kill()

    def kill(self) -> None:
        self.proc.kill()
        self.proc.wait()


def measure(kind: str, name: str, window_s: float, warmup_s: float,
            comparison: str | None = None, blas_threads: str | None = None) -> dict[str, Any]:
    """One row: CPU fraction of one core over ``window_s`` of a real-time run of ``name``.

    ``blas_threads`` is the OPENBLAS_NUM_THREADS the child gets (None: unset), so that it runs
    as ``python app.py`` would in the caller's shell.
    """
    row: dict[str, Any] = {"kind": kind, "preset": name, "speed": 1.0,
                           "comparison": comparison or "-", "window_s": window_s}
    try:
        import psutil  # noqa: F401  (only whether it is there, here)
    except ImportError as err:
        return {**row, "status": "skipped", "reason": f"psutil not installed ({err})"}
    cmd = [sys.executable, "-m", "benchmarks.runner_cpu", "--child", kind, name]
    if comparison:
        cmd += ["--compare", comparison]
    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_NUM_THREADS"}
    if blas_threads is not None:
        env["OPENBLAS_NUM_THREADS"] = blas_threads
    with tempfile.TemporaryFile("w+") as err:
        return {**row, **_measure(_Child(cmd, err, env), window_s, warmup_s)}


def _measure(child: _Child, window_s: float, warmup_s: float) -> dict[str, Any]:
    import psutil

    try:
        child.sim_time()  # ready: imports done, threads started
        time.sleep(warmup_s)
        proc = psutil.Process(child.proc.pid)
        sim0, cpu0, wall0 = child.sim_time(), proc.cpu_times(), time.perf_counter()
        time.sleep(window_s)
        sim1, cpu1, wall1 = child.sim_time(), proc.cpu_times(), time.perf_counter()
        child.stop()
    except Exception as err:  # report it in the table; the other rows still run
        child.kill()
        return {"status": "skipped", "reason": f"failed: {type(err).__name__}: {err}"}
    wall = wall1 - wall0
    cpu = (cpu1.user + cpu1.system) - (cpu0.user + cpu0.system)
    return {"status": "measured", "cpu_fraction": cpu / wall,
            "achieved_speed": (sim1 - sim0) / wall}


def run(window_s: float, warmup_s: float, kinds: Sequence[str] = KINDS,
        presets: Sequence[str] = PRESETS, blas_threads: str | None = None,
        ) -> list[dict[str, Any]]:
    """The ``dashboard_runner`` table: every kind on every preset, one after another."""
    return [measure(kind, name, window_s, warmup_s, blas_threads=blas_threads)
            for kind in kinds for name in presets]


COLUMNS = [("kind", "what"), ("preset", "preset"), ("speed", "speed"),
           ("window_s", "window s"), ("cpu_fraction", "CPU (fraction of one core)"),
           ("achieved_speed", "achieved speed"), ("status", "status")]


# --- the child --------------------------------------------------------------------------------


def _child(kind: str, name: str, comparison: str | None) -> int:
    """Run ``kind`` at real time; answer each "t" line on stdin with the simulated time."""
    # The protocol gets the real stdout; anything a library prints (viser's banner) goes to
    # stderr instead of into the answers.
    answers = os.fdopen(os.dup(1), "w", buffering=1)
    os.dup2(2, 1)
    sys.stdout = sys.stderr
    cfg = preset(name)
    if kind == "runner":
        from uuv_dash.dashboard.runner import SimRunner

        runner = SimRunner(cfg, preset=name, comparison=comparison, speed=1.0, playing=True)
        runner.start()
        stop = runner.stop
    else:
        from uuv_dash.dashboard.server import Dashboard

        dash = Dashboard(cfg, preset=name, host="127.0.0.1", port=0, comparison=comparison,
                         speed=1.0, playing=True)
        runner = dash.runner
        dash.start()
        stop = dash.stop
    try:
        for line in sys.stdin:
            if line.strip() == "stop":
                break
            print(json.dumps(runner.snapshot().t), file=answers, flush=True)
    finally:
        stop()
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--child", nargs=2, metavar=("KIND", "PRESET"), required=True)
    parser.add_argument("--compare", default=None)
    args = parser.parse_args(argv)
    kind, name = args.child
    if kind not in KINDS:
        parser.error(f"KIND must be one of {', '.join(KINDS)}")
    return _child(kind, name, args.compare)


if __name__ == "__main__":
    sys.exit(main())
