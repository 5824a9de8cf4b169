"""Allocation methods, thruster faults and disturbance schedules in the closed loop.

What the issue asks to show, measured on full 30 s runs of the presets (docs/plant.md has the
numbers): the QP's delivered-force error against pinv and scaled on both paper presets with
backstepping (which saturates); the spiral with T1 dead at 10 s, aware against unaware; the
polyline's current step at 12 s and the SMC's estimate of it. Plus the plumbing: the plant
applies the efficiencies whatever the allocation knows, and the Python inner loop of the qp
path gives the compiled period kernel's numbers exactly when it runs the pinv allocation.
"""

from __future__ import annotations

import copy
import itertools
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from oracles import current_body, damping
from support import run_cli

from uuv_dash import cli
from uuv_dash import config as conf
from uuv_dash.allocation import QpAllocator, allocate_with_faults
from uuv_dash.metrics import metrics, position_errors, stack
from uuv_dash.sim import Simulation
from uuv_dash.vehicle import VehicleModel

ROOT = Path(__file__).resolve().parents[1]


def preset(name: str, **values: Any) -> conf.RunConfig:
    cfg = conf.load(str(ROOT / "presets" / f"{name}.json"))
    return conf.with_values(cfg, {k.replace("__", "."): v for k, v in values.items()})


def rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x))))


# ---------------------------------------------------------------------------------------------
# The slower qp path is the period kernel's loop
# ---------------------------------------------------------------------------------------------

CASES = {
    "backstepping, faults, schedule, noise": ("backstepping", {
        "faults.events": [{"thruster": 2, "at": 0.55, "efficiency": 0.3},
                          {"thruster": 5, "at": 1.0, "efficiency": 0.0}],
        "faults.efficiency": [1.0, 1.0, 0.7, 1.0, 1.0],
        "disturbance.schedule": [{"at": 0.33, "current": [0.1, -0.2, 0.05], "ramp_s": 0.5},
                                 {"at": 1.2, "tau": [5.0, 0.0, -3.0, 1.0]}],
        "disturbance.noise_nu_std": [0.01, 0.0, 0.01, 0.0],
        "disturbance.noise_eta_std": [0.0, 0.01, 0.0, 0.01]}),
    "mpc-smc, unaware, step hold": ("mpc-smc", {
        "faults.events": [{"thruster": 1, "at": 0.5}], "faults.aware": False,
        "smc.command_hold": "step"}),
    "pid, scaled": ("pid", {"thrusters.allocation": "scaled",
                            "faults.events": [{"thruster": 3, "at": 0.25}]}),
}


@pytest.mark.parametrize(("controller", "values"), CASES.values(), ids=CASES)
def test_python_inner_loop_equals_the_period_kernel(controller: str, values: dict) -> None:
    """The qp path's loop with the qp call left out (so pinv or scaled decide) against the
    compiled kernel: every record field equal, bit for bit."""
    cfg = preset("spiral", **{"sim.duration": 2.0}, **values)
    compiled = Simulation(cfg, controller)
    python = Simulation(cfg, controller)
    python.qp = None
    python._steps = python._period_qp  # the compiled steps' stand-in, without its QP call
    slow = python.run()
    fast = compiled.run()
    assert len(fast) == len(slow) == 20
    for a, b in zip(fast, slow, strict=True):
        for name in ("eta", "nu", "tau", "thrust", "sat_steps", "s", "tau_est",
                     "tau_delivered", "tau_error_sq", "thrust_delivered", "efficiency"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


# ---------------------------------------------------------------------------------------------
# Faults reach the plant; the allocation knows them only when aware
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("aware", [True, False])
def test_dead_thruster_delivers_nothing_aware_or_not(aware: bool) -> None:
    cfg = preset("spiral-thruster-fault", **{"faults.aware": aware, "sim.duration": 12.0})
    records = Simulation(cfg).run()
    after = [r for r in records if r.t > 10.0 + 0.1 + 1e-9]  # periods wholly after the fault
    before = [r for r in records if r.t <= 10.0 + 1e-9]
    assert after and all(r.efficiency[0] == 0.0 for r in after)
    assert all(r.thrust_delivered[0] == 0.0 for r in after)  # the plant applies it
    assert all((r.efficiency == 1.0).all() for r in before)
    demanded_t1 = np.abs(stack(after, "thrust")[:, 0]).max()
    if aware:  # re-allocated: T1 is not asked for anything
        assert demanded_t1 == 0.0
        assert rms(stack(after, "tau_error_sq")) < 1e-20  # still delivered (round-off: N^2)
    else:  # still asked, delivering nothing: the force falls short
        assert demanded_t1 > 0.05
        assert stack(after, "tau_error_sq").sum() > 1.0


def test_efficiency_change_acts_from_the_next_step() -> None:
    """A config change of the health (the dashboard's slider) at a step boundary is in the
    plant from the next inner step on."""
    sim = Simulation(preset("spiral", **{"sim.duration": 5.0, "faults.aware": False}))
    last = sim.run(1.0)[-1]
    assert (last.efficiency == 1.0).all()
    np.testing.assert_array_equal(last.thrust_delivered, last.thrust)  # healthy, unsaturated
    sim.set_config(conf.with_values(sim.cfg, {"faults.efficiency[1]": 0.5}))
    rec = sim.step()
    np.testing.assert_array_equal(rec.efficiency, [1.0, 0.5, 1.0, 1.0, 1.0])
    # unaware: the same demand, half of it delivered by T2 from the first inner step on
    assert rec.thrust_delivered[1] == 0.5 * rec.thrust[1] != 0.0
    np.testing.assert_array_equal(rec.thrust_delivered[[0, 2, 3, 4]], rec.thrust[[0, 2, 3, 4]])


# ---------------------------------------------------------------------------------------------
# Must show: delivered-force error of the three methods, backstepping on both paper presets
# ---------------------------------------------------------------------------------------------


def demanded_forces(name: str) -> tuple[np.ndarray, Simulation]:
    """Every inner step's demanded tau (n, 4) of the preset's backstepping run with the qp
    allocation (the demand the qp path hands its allocator), and the simulation."""
    sim = Simulation(preset(name, **{"thrusters.allocation": "qp"}), "backstepping")
    assert sim.qp is not None
    taus: list[np.ndarray] = []
    solve = sim.qp.solve

    def recording(tau: np.ndarray) -> np.ndarray:
        taus.append(np.array(tau))
        return solve(tau)

    sim.qp.solve = recording  # type: ignore[method-assign]
    sim.run()
    return np.array(taus), sim


@pytest.mark.parametrize("name", ["spiral", "polyline"])
def test_qp_delivers_the_least_weighted_error_on_the_same_demands(name: str) -> None:
    """The three methods on one run's demands (every inner step, 3000): the QP's W-weighted
    delivered-force error is the least, for the config's W and for a yaw-heavy W."""
    taus, sim = demanded_forces(name)
    assert len(taus) == 3000
    B, pinv, f_max = sim.thrusters.B, sim.thrusters.B_pinv, sim.thrusters.f_max
    ones = np.ones(5)
    for weights in (np.ones(4), np.array([1.0, 1.0, 1.0, 10.0])):
        qp = QpAllocator(B, f_max, weights)
        err = {"pinv": [], "scaled": [], "qp": []}
        for tau in taus:
            for method in ("pinv", "scaled"):
                f, f_cmd, out, norm = (np.empty(n) for n in (5, 5, 4, 5))
                allocate_with_faults(tau, B, pinv, ones, f_max, True, method == "scaled", f,
                                     f_cmd, out, norm)
                err[method].append(out - tau)
            err["qp"].append(B @ qp.solve(tau) - tau)
        total = {m: float(np.sqrt(np.mean(np.sum((weights * np.array(e)) ** 2, axis=1))))
                 for m, e in err.items()}
        assert total["qp"] <= total["pinv"] * (1 + 1e-12)
        assert total["qp"] <= total["scaled"] * (1 + 1e-12)
        assert total["qp"] < total["scaled"] * 0.999  # scaling loses more than it must
        assert qp.counts["unpolished"] == 0


@pytest.mark.parametrize("name", ["spiral", "polyline"])
def test_closed_loop_delivered_error_metric(name: str) -> None:
    """The metric of each method's own closed-loop run: recomputed from the records, zero (but
    round-off) where nothing saturates, and the scaled method's heave error the largest (it
    shrinks heave with everything else); qp and pinv within 0.1 % of each other (backstepping's
    demands are far beyond reach: every thruster is at its limit, whatever the method)."""
    out = {}
    for method in ("pinv", "scaled", "qp"):
        cfg = preset(name, **{"thrusters.allocation": method})
        records = Simulation(cfg, "backstepping").run()
        m = metrics(records, cfg, "backstepping")
        err = stack(records, "tau_error_sq")
        np.testing.assert_allclose(m["delivered_tau_error_rms"],
                                   np.sqrt(err.sum(axis=0) / (len(records) * 10)), rtol=1e-12)
        assert (err[stack(records, "sat_steps").sum(axis=1) == 0] < 1e-20).all()  # round-off
        assert max(abs(v) for v in m["peak_delivered_thrust_norm"]) <= 1.0 + 1e-12
        out[method] = np.array(m["delivered_tau_error_rms"])
    assert out["scaled"][2] > out["qp"][2] and out["scaled"][2] > out["pinv"][2]
    total = {k: float(np.linalg.norm(v)) for k, v in out.items()}
    assert abs(total["qp"] - total["pinv"]) < 1e-3 * total["pinv"]
    assert total["qp"] < total["scaled"]


# ---------------------------------------------------------------------------------------------
# Must show: spiral, T1 dead at 10 s, MPC-SMC, aware against unaware
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("method", ["pinv", "qp"])
def test_aware_allocation_survives_a_dead_thruster(method: str) -> None:
    errors = {}
    for aware in (True, False):
        cfg = preset("spiral-thruster-fault",
                     **{"faults.aware": aware, "thrusters.allocation": method})
        sim = Simulation(cfg)
        records = sim.run()
        assert len(records) == 300 and not sim.diverged
        assert all(np.isfinite(np.concatenate([r.eta, r.nu, r.tau])).all() for r in records)
        m = metrics(records, cfg)
        assert m["cmd_limit_violations"] == 0 and m["solver_failures"] == 0
        t = stack(records, "t")
        errors[aware] = rms(position_errors(records)[t > 15.0 + 1e-9])
    assert errors[True] < 0.1
    assert errors[False] >= 3.0 * errors[True]
    assert errors[False] > 0.1  # unaware, the fault really shows


# ---------------------------------------------------------------------------------------------
# Must show: the polyline's cross current from 12 s, and the SMC's estimate of it
# ---------------------------------------------------------------------------------------------


def test_current_step_shows_a_transient_and_the_estimate_converges() -> None:
    base = Simulation(preset("polyline")).run()
    step_cfg = preset("polyline-current-step")
    step = Simulation(step_cfg).run()
    t = stack(base, "t")
    before = t <= 12.0 + 1e-9
    for a, b in zip(base, step, strict=True):  # nothing differs before the step
        if a.t <= 12.0 + 1e-9:
            np.testing.assert_array_equal(a.eta, b.eta)
    # The transient: the path leaves the undisturbed run's by centimetres, then comes back.
    dev = np.linalg.norm(stack(step, "eta")[:, :3] - stack(base, "eta")[:, :3], axis=1)
    assert dev[before].max() == 0.0
    first = (t > 12.0) & (t <= 16.0)
    late = (t > 18.0) & (t <= 20.0)
    assert dev[first].max() > 0.02
    assert dev[late].max() < 0.5 * dev[first].max()
    # The disturbance the current adds, as the model sees it: D(nu) nu - D(nu_r) nu_r.
    plant = VehicleModel.from_config(step_cfg.vehicle)
    current = np.array(step_cfg.disturbance.schedule[0].current)
    d = np.array([damping(plant, r.nu) - damping(plant, r.nu - current_body(r.eta[3], current))
                  for r in step])
    est = stack(step, "tau_est")  # converges to -d (smc.py)
    gap = np.abs(est[:, 1] + d[:, 1]) / np.abs(d[:, 1])

    def window(lo: float, hi: float) -> np.ndarray:
        return (t > lo + 1e-9) & (t <= hi + 1e-9)

    assert np.abs(d[window(19.0, 20.0), 1]).mean() > 20.0  # about 30 N of sway
    assert gap[window(12.0, 12.5)].mean() > 0.9  # it starts from nothing
    means = [gap[window(lo, lo + 1.0)].mean() for lo in (13.0, 15.0, 17.0, 19.0)]
    assert all(a > b for a, b in itertools.pairwise(means))  # steadily closing
    assert means[-1] < 0.1  # within 10 % by the end of the segment


# ---------------------------------------------------------------------------------------------
# The CLI
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize(("change", "field"), [
    ({"faults": {"events": [{"thruster": 7, "at": 10.0}]}}, "faults.events[0].thruster"),
    ({"faults": {"events": [{"thruster": 1, "at": 1.0, "efficiency": 2.0}]}},
     "faults.events[0].efficiency"),
    ({"disturbance": {"schedule": [{"at": 5.0}, {"at": 4.0}]}}, "disturbance.schedule[1].at"),
    ({"disturbance": {"schedule": [{"at": 5.0, "ramp": 1.0}]}}, "disturbance.schedule[0].ramp"),
    ({"thrusters": {"allocation": "lp"}}, "thrusters.allocation"),
])
def test_cli_names_the_bad_field_and_exits_2(tmp_path: Path, change: dict, field: str) -> None:
    doc = json.loads((ROOT / "presets" / "spiral.json").read_text(encoding="utf-8"))
    for section, values in change.items():
        doc[section] = {**doc[section], **copy.deepcopy(values)}
    f = tmp_path / "bad.json"
    f.write_text(json.dumps(doc), encoding="utf-8")
    code, stdout, stderr = run_cli(["run", str(f)])
    assert code == cli.EXIT_BAD_INPUT and stdout == ""
    assert len(stderr.splitlines()) == 1 and f": {field}:" in stderr


def test_cli_set_reaches_the_new_sections(tmp_path: Path) -> None:
    code, _, stderr = run_cli(["run", str(ROOT / "presets" / "spiral.json"),
                               "--set", "faults.efficiency[9]=0.5"])
    assert code == cli.EXIT_BAD_INPUT and "faults.efficiency[9]" in stderr
    out = tmp_path / "m.json"
    code, _, stderr = run_cli([
        "run", str(ROOT / "presets" / "spiral-thruster-fault.json"), "--json", str(out),
        "--set", "sim.duration=12", "--set", "faults.aware=false",
        "--set", "thrusters.allocation=qp"])
    assert code == 0, stderr
    doc = json.loads(out.read_text(encoding="utf-8"))
    assert doc["config"]["faults"]["aware"] is False
    assert doc["config"]["thrusters"]["allocation"] == "qp"
    assert doc["metrics"]["delivered_tau_error_rms"][0] > 1.0  # T1 dead, unaware
