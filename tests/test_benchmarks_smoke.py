"""The benchmark runs end to end (``python -m benchmarks --quick``) and writes complete results.

Only that it runs and what it reports: no timing is asserted (CI machines are shared and noisy).
Peers that are not installed (the ``bench`` extra) must be reported as skipped, not fail.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

# The module's tests share one benchmark run (a module fixture): keep them on one worker.
pytestmark = pytest.mark.xdist_group("benchmarks")

TABLES = ("mpc_step", "mpc_step_split", "peers", "closed_loop", "closed_loop_split",
          "dashboard_runner", "sweep", "vehicles", "vehicles_sweep", "targets")
SIZES = [(10, 5), (20, 10), (30, 30)]


@pytest.fixture(scope="module")
def results(root: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    out = tmp_path_factory.mktemp("bench") / "results.json"
    committed = root / "benchmarks" / "results.json"
    before = committed.read_bytes() if committed.exists() else None
    proc = subprocess.run([sys.executable, "-m", "benchmarks", "--quick", "--out", str(out)],
                          cwd=root, capture_output=True, text=True, timeout=3600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    # --out is honoured: the committed results are left alone
    assert (committed.read_bytes() if committed.exists() else None) == before
    return json.loads(out.read_text(encoding="utf-8"))


def test_every_table_and_the_machine_are_there(results: dict[str, Any]) -> None:
    for name in TABLES:
        assert results[name], name
    machine = results["machine"]
    for key in ("cpu_model", "logical_cores", "python", "date"):
        assert machine[key]
    assert machine["versions"]["numpy"] and machine["versions"]["piqp"]
    assert results["quick"] is True


def test_mpc_step_rows_cover_every_size(results: dict[str, Any]) -> None:
    rows = results["mpc_step"]
    assert [(r["np"], r["nc"]) for r in rows] == SIZES
    for r in rows:
        assert r["step_median_ms"] > 0 and r["bare_median_ms"] > 0
        assert r["ratio_median"] == pytest.approx(r["step_median_ms"] / r["bare_median_ms"])
        # the step solves the very QP the bare solver is given
        assert r["step_vs_bare_max_abs_dev"] < 1e-6


def test_every_peer_solved_to_tolerance_or_is_skipped(results: dict[str, Any]) -> None:
    rows = results["peers"]
    assert {r["peer"] for r in rows} >= {"cvxpy + OSQP", "CasADi nlpsol + IPOPT"}
    for r in rows:
        assert (r["np"], r["nc"]) in SIZES
        if r["status"] == "skipped":
            assert r["reason"]
            continue
        assert r["status"] == "solved", r
        # |x - x_PIQP| <= 1e-5 + 1e-5 |x_PIQP| elementwise, as a fraction of the allowance
        assert r["tolerance_used"] <= 1.0, r
        assert r["max_abs_dev"] < 1e-4
        # the ratios come from our step and the bare solve timed in the peer's own turns
        assert r["our_step_median_ms"] > 0 and r["bare_median_ms"] > 0
        assert r["ratio_to_our_step"] == pytest.approx(r["median_ms"] / r["our_step_median_ms"])
        assert r["ratio_to_bare_piqp"] == pytest.approx(r["median_ms"] / r["bare_median_ms"])


def test_closed_loop_has_every_controller_on_both_presets(results: dict[str, Any]) -> None:
    got = {(r["preset"], r["controller"]) for r in results["closed_loop"]}
    assert got == {(p, c) for p in ("spiral", "polyline")
                   for c in ("mpc-smc", "backstepping", "pid")}
    assert all(r["rtf_median"] > 0 for r in results["closed_loop"])


def test_dashboard_runner_was_measured(results: dict[str, Any]) -> None:
    runner = [r for r in results["dashboard_runner"] if r["kind"] == "runner"]
    assert runner
    for r in runner:
        assert r["status"] in ("measured", "skipped")
        if r["status"] == "measured":
            assert r["cpu_fraction"] >= 0.0 and r["achieved_speed"] > 0


def test_targets_name_a_goal_and_a_verdict(results: dict[str, Any]) -> None:
    for t in results["targets"]:
        assert t["target"] and t["op"] in ("<=", ">=", "<")
        assert t["met"] in (True, False, None)


def test_sweep_rows_cover_every_engine(results: dict[str, Any]) -> None:
    rows = {(r["engine"], r["workers"]): r for r in results["sweep"]}
    assert set(rows) == {("inline", 1), ("local", 1), ("local", 2), ("dask", 2)}
    for r in rows.values():
        assert r["throughput_median"] > 0 and r["run_ms"] > 0
        assert r["overhead_ms"] == pytest.approx(
            r["sweep_mean_s"] * r["workers"] / r["runs"] * 1e3 - r["run_ms"])
    assert rows["local", 1]["speedup_vs_local_1"] == pytest.approx(1.0)
    names = {t["target"] for t in results["targets"]}
    assert any(n.startswith("sweep throughput, local pool") for n in names)


def test_vehicle_rows_pair_each_vehicle_s_two_plants(results: dict[str, Any]) -> None:
    rows = {(r["vehicle"], r["plant"]): r for r in results["vehicles"]}
    assert set(rows) == {(v, p) for v in ("falcon", "bluerov2-heavy", "rexrov")
                         for p in ("4dof", "6dof")}
    assert rows["falcon", "6dof"]["thrusters"] == 5 and rows["rexrov", "4dof"]["thrusters"] == 8
    for (vehicle, plant), r in rows.items():
        assert r["rtf_cpu_median"] == pytest.approx(r["sim_s"] / r["cpu_median_s"])
        if plant == "4dof":
            assert r["six_over_four"] is None
        else:  # the ratio is formed from the two rows of this run
            assert r["six_over_four"] == pytest.approx(
                rows[vehicle, "4dof"]["cpu_median_s"] / r["cpu_median_s"])
    sweeps = {(r["vehicle"], r["workers"]): r for r in results["vehicles_sweep"]}
    assert set(sweeps) == {(v, w) for v in ("falcon", "bluerov2-heavy") for w in (1, 2)}
    for (_, w), r in sweeps.items():
        assert r["throughput_median"] > 0 and r["run_ms"] > 0
        assert r["vs_falcon"] == pytest.approx(
            r["throughput_median"] / sweeps["falcon", w]["throughput_median"])
    assert any(t["target"].startswith("closed loop, 6-DOF / 4-DOF") and t["value"] is not None
               for t in results["targets"])
