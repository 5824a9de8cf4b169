"""uuv_dash.jit: kernels that call kernels of other files are recompiled after an edit of those
files (numba's own cache would keep a stale copy), kernels compile from a background thread,
and ``floats`` gives the one array type the kernels are called with."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from uuv_dash.jit import floats

ROOT = Path(__file__).resolve().parents[1]
CALLEE = "from uuv_dash.jit import kernel\n\n\n@kernel\ndef f(x):\n    return x + {}\n"
CALLER = textwrap.dedent("""\
    from callee import f

    from uuv_dash.jit import kernel


    @kernel
    def g(x):
        return 2.0 * f(x)
    """)
PROBE = ("import caller; print(caller.g(1.0), caller.g.stats.cache_hits.total(), "
         "caller.g.stats.cache_misses.total())")


def _run(cwd: Path, code: str, env: dict[str, str], timeout: float = 1200.0) -> str:
    proc = subprocess.run([sys.executable, "-c", code], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=timeout)
    assert proc.returncode == 0, proc.stderr
    return proc.stdout.strip()


def _env(**extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env["PYTHONPATH"] = os.pathsep.join([".", str(ROOT)])
    return {**env, **extra}


@pytest.mark.parametrize("cache_dir", [False, True], ids=["in-tree", "NUMBA_CACHE_DIR"])
def test_caller_is_recompiled_after_an_edit_of_its_callees_file(tmp_path: Path,
                                                               cache_dir: bool) -> None:
    (tmp_path / "callee.py").write_text(CALLEE.format("1.0"))
    (tmp_path / "caller.py").write_text(CALLER)
    env = _env(**({"NUMBA_CACHE_DIR": str(tmp_path / "cache")} if cache_dir else {}))
    assert _run(tmp_path, PROBE, env) == "4.0 0 1"  # compiled, then cached...
    assert _run(tmp_path, PROBE, env) == "4.0 1 0"  # ...and loaded from the cache
    (tmp_path / "callee.py").write_text(CALLEE.format("2.0"))  # same size: the edit only
    assert _run(tmp_path, PROBE, env) == "6.0 0 1"  # not the stale 4.0
    assert _run(tmp_path, PROBE, env) == "6.0 1 0"


PRUNE = ("import sys, caller; from uuv_dash.jit import prune_stale_caches; caller.g(1.0); "
         "print(len(prune_stale_caches(float(sys.argv[1]))))")


def test_stale_cache_folders_are_pruned_and_the_live_one_kept(tmp_path: Path) -> None:
    (tmp_path / "callee.py").write_text(CALLEE.format("1.0"))
    (tmp_path / "caller.py").write_text(CALLER)
    env = _env()
    cache = tmp_path / "__pycache__"

    def folders() -> set[str]:
        return {p.name for p in cache.glob("kernels-*")}

    def prune(min_age_s: float) -> str:
        return _run(tmp_path, PRUNE.replace("sys.argv[1]", repr(min_age_s)), env)

    assert prune(0.0) == "0"
    first = folders()
    assert len(first) == 1
    (tmp_path / "callee.py").write_text(CALLEE.format("2.0"))
    assert prune(3600.0) == "0"  # the old folder is too recent to be taken for abandoned
    both = folders()
    assert len(both) == 2 and first < both
    assert prune(0.0) == "1"  # no kernel of this process uses it: gone
    assert folders() == both - first
    assert _run(tmp_path, PROBE, env) == "6.0 1 0"  # the live one still serves its kernel


def test_kernels_compile_from_a_background_thread(tmp_path: Path) -> None:
    """As the dashboard's runner thread does on a first start: an empty cache, three
    simulations compiling at once in threads."""
    code = textwrap.dedent("""\
        import threading
        from uuv_dash import config
        from uuv_dash.sim import Simulation
        cfg = config.with_values(config.load("presets/spiral.json"), {"sim.duration": 0.3})
        out = {}
        def run(c):
            out[c] = [r.status for r in Simulation(cfg, c).run()]
        threads = [threading.Thread(target=run, args=(c,))
                   for c in ("mpc-smc", "backstepping", "pid")]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        print(sorted((c, s[-1], len(s)) for c, s in out.items()))
        """)
    out = _run(ROOT, code, _env(NUMBA_CACHE_DIR=str(tmp_path)), timeout=3600.0)
    assert out == str([("backstepping", "ok", 3), ("mpc-smc", "solved", 3), ("pid", "ok", 3)])


def test_floats_gives_contiguous_writable_float64_and_copies_only_when_needed() -> None:
    a = np.arange(4.0)
    assert floats(a) is a
    for v in (np.arange(4), [0, 1, 2, 3], np.arange(8.0)[::2], np.broadcast_to(1.0, (4,)),
              np.arange(4.0).reshape(2, 2).T):
        b = floats(v)
        assert b.dtype == np.float64 and b.flags.c_contiguous and b.flags.writeable
    frozen = np.arange(4.0)
    frozen.setflags(write=False)
    assert floats(frozen) is not frozen and floats(frozen).flags.writeable
    np.testing.assert_array_equal(floats(2.5, (4,)), [2.5] * 4)
