"""The closed loop: determinism, seeded noise, reset, live config changes, divergence, a golden run.

Controllers are the baselines (backstepping feeds the SMC inner loop; PID is force level); the
MPC's own tests live in test_mpc.py.
"""

from __future__ import annotations

import copy
import dataclasses

import numpy as np
import pytest
from oracles import allocate, pid_step, plant_step, smc_control
from support import PlantFault

from uuv_dash import config
from uuv_dash.baselines import Backstepping, Pid
from uuv_dash.config import BacksteppingConfig, RunConfig
from uuv_dash.sim import DivergedError, Simulation, StepRecord, run_config

WALL_CLOCK = {"solve_time_s", "step_time_s"}  # measured compute times: never deterministic
NOISE = {"disturbance.noise_eta_std": [0.01, 0.01, 0.01, 0.005],
         "disturbance.noise_nu_std": [0.005, 0.005, 0.005, 0.002]}


def short(cfg: RunConfig, seconds: float = 3.0, **values: object) -> RunConfig:
    return config.with_values(cfg, {"sim.duration": seconds, **values})


def assert_same_records(a: list[StepRecord], b: list[StepRecord]) -> None:
    assert len(a) == len(b) > 0
    for ra, rb in zip(a, b, strict=True):
        for f in dataclasses.fields(StepRecord):
            if f.name in WALL_CLOCK:
                continue
            va, vb = getattr(ra, f.name), getattr(rb, f.name)
            if isinstance(va, np.ndarray):
                np.testing.assert_array_equal(va, vb, err_msg=f"{f.name} at t = {ra.t}")
            else:
                assert va == vb, (f.name, ra.t)


def final_eta(records: list[StepRecord]) -> np.ndarray:
    return records[-1].eta


# ---------------------------------------------------------------------------------------------
# Records and timing
# ---------------------------------------------------------------------------------------------


def test_one_record_per_control_period(spiral_cfg: RunConfig) -> None:
    cfg = short(spiral_cfg, 2.0)
    sim = Simulation(cfg, "backstepping")
    records = sim.run()
    assert len(records) == 20 and sim.done
    np.testing.assert_allclose([r.t for r in records], 0.1 * np.arange(1, 21), rtol=0, atol=1e-12)
    prev = np.array(cfg.initial_state.nu)  # the "previous command" at t = 0
    for r in records:
        assert r.eta.shape == r.nu.shape == r.tau.shape == r.s.shape == (4,)
        assert r.thrust.shape == r.sat_steps.shape == (5,)
        assert r.predicted is None and r.status == "ok"
        np.testing.assert_allclose(r.dnu_cmd, r.nu_cmd - prev, rtol=0, atol=1e-15)
        prev = r.nu_cmd
        # a thruster counted as saturated in some inner step has a peak demand above 1
        assert np.all((r.sat_steps > 0) == (np.abs(r.thrust) > 1.0))
        assert np.all((r.sat_steps >= 0) & (r.sat_steps <= cfg.inner_steps))
        eta_d, _, nu_d = sim.reference.at(r.t)
        np.testing.assert_array_equal(r.eta_d, eta_d)
        np.testing.assert_array_equal(r.nu_d, nu_d)
    assert sim.t == pytest.approx(2.0, abs=1e-12) and sim.k == 20
    assert sim.run() == []  # already done


def test_run_with_explicit_duration_and_run_config(spiral_cfg: RunConfig) -> None:
    sim = Simulation(spiral_cfg, "backstepping")
    first = sim.run(0.5)
    assert len(first) == 5 and not sim.done
    rest = sim.run(1.0)
    assert len(rest) == 5
    whole = run_config(short(spiral_cfg, 1.0), "backstepping")
    assert_same_records(first + rest, whole)


def test_controller_argument_overrides_the_config(spiral_cfg: RunConfig) -> None:
    cfg = short(spiral_cfg, 0.5, controller="pid")
    assert Simulation(cfg).controller == "pid"
    assert Simulation(cfg, "backstepping").controller == "backstepping"
    assert np.isnan(Simulation(cfg).step().nu_cmd).all()


# ---------------------------------------------------------------------------------------------
# Determinism, noise, reset
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("controller", ["backstepping", "pid"])
def test_two_runs_are_identical(spiral_cfg: RunConfig, controller: str) -> None:
    cfg = short(spiral_cfg)
    assert_same_records(Simulation(cfg, controller).run(), Simulation(cfg, controller).run())


def test_seed_is_irrelevant_without_noise(spiral_cfg: RunConfig) -> None:
    a = Simulation(short(spiral_cfg, 1.0, **{"sim.seed": 1}), "backstepping").run()
    b = Simulation(short(spiral_cfg, 1.0, **{"sim.seed": 2}), "backstepping").run()
    assert_same_records(a, b)


@pytest.mark.parametrize("controller", ["backstepping", "pid"])
def test_seeded_noise_changes_the_run_reproducibly(spiral_cfg: RunConfig,
                                                   controller: str) -> None:
    clean = Simulation(short(spiral_cfg), controller).run()
    noisy_cfg = short(spiral_cfg, **NOISE, **{"sim.seed": 7})
    noisy = Simulation(noisy_cfg, controller).run()
    again = Simulation(noisy_cfg, controller).run()
    other = Simulation(config.with_values(noisy_cfg, {"sim.seed": 8}), controller).run()
    assert_same_records(noisy, again)
    assert not np.array_equal(final_eta(noisy), final_eta(clean))
    assert not np.array_equal(final_eta(noisy), final_eta(other))
    # small noise, small effect: the runs stay near each other
    assert np.abs(final_eta(noisy) - final_eta(clean)).max() < 0.2


@pytest.mark.parametrize("which", ["disturbance.noise_eta_std", "disturbance.noise_nu_std"])
def test_each_noise_channel_reaches_the_controller(spiral_cfg: RunConfig, which: str) -> None:
    clean = Simulation(short(spiral_cfg, 1.0), "backstepping").run()
    noisy = Simulation(short(spiral_cfg, 1.0, **{which: NOISE[which]}), "backstepping").run()
    assert not np.array_equal(final_eta(noisy), final_eta(clean))


@pytest.mark.parametrize("controller", ["backstepping", "pid"])
def test_reset_restores_the_initial_state(spiral_cfg: RunConfig, controller: str) -> None:
    cfg = short(spiral_cfg, 2.0, **NOISE)
    sim = Simulation(cfg, controller)
    first = sim.run()
    assert sim.t > 0
    sim.reset()
    assert sim.t == 0.0 and sim.k == 0 and not sim.diverged and not sim.done
    np.testing.assert_array_equal(sim.eta, cfg.initial_state.eta)
    np.testing.assert_array_equal(sim.nu, cfg.initial_state.nu)
    np.testing.assert_array_equal(sim.nu_cmd, cfg.initial_state.nu)
    for name in ("sigma1", "sigma2", "tau_est"):
        np.testing.assert_array_equal(getattr(sim.smc_state, name), 0.0)
    if sim.pid is not None:
        np.testing.assert_array_equal(sim.pid.integral, 0.0)
    # the noise generator is re-seeded too: the rerun is the same run
    assert_same_records(sim.run(), first)


# ---------------------------------------------------------------------------------------------
# Live config changes
# ---------------------------------------------------------------------------------------------


def test_set_config_keeps_state_and_applies_a_new_gain_next_step(spiral_cfg: RunConfig) -> None:
    sim = Simulation(spiral_cfg, "backstepping")
    sim.run(1.0)
    t, k, eta, nu, cmd, smc = sim.t, sim.k, sim.eta, sim.nu, sim.nu_cmd, sim.smc_state
    new_cfg = config.with_values(spiral_cfg, {"backstepping.k": [3.0, 4.0, 5.0]})
    sim.set_config(new_cfg)
    assert sim.cfg is new_cfg
    assert (sim.t, sim.k) == (t, k)
    assert sim.eta is eta and sim.nu is nu and sim.nu_cmd is cmd and sim.smc_state is smc
    record = sim.step()
    eta_d, _, nu_d = sim.reference.at(t)
    expected = Backstepping(BacksteppingConfig(k=(3.0, 4.0, 5.0))).command(eta_d, nu_d, eta)
    old = Backstepping(spiral_cfg.backstepping).command(eta_d, nu_d, eta)
    np.testing.assert_allclose(record.nu_cmd, expected, rtol=0, atol=1e-14)
    assert np.abs(expected - old).max() > 1e-3  # the change is visible in this step


def test_set_config_equals_a_fresh_sim_from_the_same_state(spiral_cfg: RunConfig) -> None:
    """A changed SMC gain and disturbance take effect at the next step, exactly as if a
    simulator built with the new config had been put in the same state."""
    sim = Simulation(spiral_cfg, "backstepping")
    sim.run(1.5)
    new_cfg = config.with_values(spiral_cfg, {"smc.k": [50.0, 60.0, 70.0, 5.0],
                                         "disturbance.tau": [5.0, -5.0, 2.0, 0.5]})
    twin = Simulation(new_cfg, "backstepping")
    for name in ("t", "k", "eta", "nu", "nu_cmd", "smc_state", "_saturated"):
        setattr(twin, name, getattr(sim, name))
    unchanged = Simulation(spiral_cfg, "backstepping")
    unchanged.run(1.5)
    sim.set_config(new_cfg)
    a, b, c = sim.step(), twin.step(), unchanged.step()
    assert_same_records([a], [b])
    assert not np.array_equal(a.tau, c.tau)


def test_set_config_keeps_the_pid_integral(spiral_cfg: RunConfig) -> None:
    sim = Simulation(spiral_cfg, "pid")
    sim.run(1.0)
    integral = sim.pid.integral.copy()
    assert np.abs(integral).max() > 0
    sim.set_config(config.with_values(spiral_cfg, {"pid.kp": [50.0, 50.0, 50.0, 50.0]}))
    np.testing.assert_array_equal(sim.pid.integral, integral)
    np.testing.assert_array_equal(sim.pid.kp, 50.0)


def test_set_config_duration_is_hot_the_initial_state_restarts(spiral_cfg: RunConfig) -> None:
    sim = Simulation(spiral_cfg, "backstepping")
    sim.run(1.0)
    eta = sim.eta.copy()
    assert sim.set_config(config.with_values(spiral_cfg, {"sim.duration": 0.5})) == "hot"
    assert sim.done and sim.t == pytest.approx(1.0)
    np.testing.assert_array_equal(sim.eta, eta)
    shorter = sim.cfg
    assert sim.set_config(config.with_values(shorter, {
        "initial_state.eta": [5.0, 5.0, 5.0, 0.0]})) == "restart"
    assert sim.t == 0.0 and not sim.done and sim.controller == "backstepping"
    np.testing.assert_array_equal(sim.eta, [5.0, 5.0, 5.0, 0.0])


# ---------------------------------------------------------------------------------------------
# Divergence
# ---------------------------------------------------------------------------------------------


@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # overflow on the way to inf is the point
def test_blow_up_sets_diverged_and_further_steps_raise(spiral_cfg: RunConfig) -> None:
    # absurd PID gain with unsaturated thrusters and a coarse inner step: explicit instability
    cfg = config.with_values(spiral_cfg, {"pid.kp": [1e7] * 4, "thrusters.saturate": False,
                                     "sim.inner_dt": 0.1})
    sim = Simulation(cfg, "pid")
    records = sim.run()
    assert 0 < len(records) < 300  # stopped early
    assert records[-1].status == "diverged" and sim.diverged
    assert all(r.status == "ok" for r in records[:-1])
    # stopped at the first period beyond 1e3 m/s (``divergence``), before the state overflows
    assert np.max(np.abs(records[-1].nu)) > 1e3 and sim.divergence.startswith("plant state")
    with pytest.raises(DivergedError, match="plant state"):
        sim.step()
    assert sim.run() == []
    sim.reset()  # reset recovers
    assert not sim.diverged
    assert np.all(np.isfinite(sim.step().eta))


def test_non_finite_plant_output_is_caught(spiral_cfg: RunConfig,
                                           monkeypatch: pytest.MonkeyPatch) -> None:
    sim = Simulation(spiral_cfg, "backstepping")
    assert all(r.status == "ok" for r in sim.run(0.3))
    PlantFault(monkeypatch, first=0, dof=1)  # a NaN sway velocity from the next period on
    record = sim.step()
    assert record.status == "diverged" and sim.diverged
    assert np.isnan(record.nu[1])
    with pytest.raises(DivergedError):
        sim.step()


# ---------------------------------------------------------------------------------------------
# The period kernel against the pieces' array APIs, inner step by inner step
# ---------------------------------------------------------------------------------------------


def stepwise_period(sim: Simulation, before: dict, cmd: np.ndarray) -> dict:
    """The control period ``sim`` has just run, rebuilt from ``before`` (its state then) with
    the array APIs, one inner step at a time: AdaptiveSmc.control or Pid.force,
    Thrusters.allocate, the RK4 step. The noise is drawn per measurement with
    ``rng.normal(0, std)``, eta then nu, from a copy of the generator as it was; ``cmd`` is
    the period's outer command."""
    cfg, d = sim.cfg, sim.cfg.disturbance
    n, dt = cfg.inner_steps, cfg.sim.inner_dt
    rng = before["rng"]

    def measure(eta: np.ndarray, nu: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if any(d.noise_eta_std):
            eta = eta + rng.normal(0.0, d.noise_eta_std)
        if any(d.noise_nu_std):
            nu = nu + rng.normal(0.0, d.noise_nu_std)
        return eta, nu

    eta, nu = before["eta"], before["nu"]
    eta_m, nu_m = measure(eta, nu)
    prev, ramp = before["nu_cmd"], cfg.smc.command_hold == "ramp"
    dnu = cmd - prev
    state, saturated, s = before["smc_state"], before["saturated"], np.zeros(4)
    pid = None
    if sim.pid is not None:
        pid = Pid(cfg.pid)
        pid.integral = before["integral"]
        ref = sim.reference.window(before["t"] + dt * np.arange(n))
    taus, demands = [], []
    for i in range(n):
        if i > 0:
            eta_m, nu_m = measure(eta, nu)
        if pid is not None:
            tau = pid_step(pid, ref.eta[i], ref.eta_dot[i], eta_m, nu_m, dt)
        else:
            nu_c = prev + (i + 1) / n * dnu if ramp else cmd
            rate = dnu / (n * dt) if ramp else np.zeros(4)
            out = smc_control(sim.smc, state, nu_c, rate, nu_m, dt, saturated)
            tau, s, state = out.tau, out.s, out.state
        alloc = allocate(sim.thrusters, tau)
        taus.append(tau)
        demands.append(alloc.norm_demand)
        saturated = cfg.thrusters.saturate and bool(np.any(np.abs(alloc.norm_demand) > 1.0))
        eta, nu = plant_step(sim.plant, eta, nu, alloc.tau_applied, dt, sim.current, sim.tau_d)
    demand = np.array(demands)
    peak_row = np.abs(demand).argmax(axis=0)  # the first of equal magnitudes
    return {"eta": eta, "nu": nu, "tau": np.sum(taus, axis=0) / n, "s": s,
            "thrust": demand[peak_row, np.arange(5)], "sat_steps": (np.abs(demand) > 1.0).sum(0),
            "smc_state": state, "integral": None if pid is None else pid.integral,
            "saturated": saturated}


PERIOD_CASES = {
    "backstepping": ("backstepping", {}),  # its speed jumps saturate the thrusters
    "noise, held command, current, disturbance, mismatch": ("backstepping", {
        **NOISE, "smc.command_hold": "step", "disturbance.current": [0.2, -0.1, 0.05],
        "disturbance.tau": [5.0, -5.0, 2.0, 0.5], "disturbance.mass_mismatch": 0.2,
        "disturbance.damping_mismatch": -0.3}),
    "no feed-forward, pose noise only": ("backstepping", {
        "smc.feedforward": False, "disturbance.noise_eta_std": [0.02, 0.0, 0.01, 0.0]}),
    "mpc-smc, velocity noise only": ("mpc-smc", {
        "disturbance.noise_nu_std": [0.0, 0.01, 0.0, 0.005]}),
    "pid with noise": ("pid", NOISE),
    "pid, no saturation": ("pid", {"thrusters.saturate": False}),
}


@pytest.mark.parametrize(("controller", "values"), PERIOD_CASES.values(), ids=PERIOD_CASES)
def test_period_kernel_equals_the_pieces_step_by_step(spiral_cfg: RunConfig, controller: str,
                                                      values: dict) -> None:
    sim = Simulation(short(spiral_cfg, 2.0, **values), controller)
    sat_steps = []
    while not sim.done:
        before = {"eta": sim.eta, "nu": sim.nu, "nu_cmd": sim.nu_cmd, "t": sim.t,
                  "smc_state": sim.smc_state, "saturated": sim._saturated,
                  "integral": None if sim.pid is None else sim.pid.integral.copy(),
                  "rng": copy.deepcopy(sim.rng)}
        record = sim.step()
        want = stepwise_period(sim, before, record.nu_cmd)
        for name in ("eta", "nu", "tau", "thrust", "s"):
            np.testing.assert_allclose(getattr(record, name), want[name], rtol=1e-12,
                                       atol=1e-12, err_msg=f"{name} at t = {record.t}")
        np.testing.assert_array_equal(record.sat_steps, want["sat_steps"])
        assert sim._saturated == want["saturated"]
        if sim.pid is None:
            for name in ("sigma1", "sigma2", "tau_est"):
                np.testing.assert_allclose(getattr(sim.smc_state, name),
                                           getattr(want["smc_state"], name), rtol=1e-12,
                                           atol=1e-12)
        else:
            np.testing.assert_allclose(sim.pid.integral, want["integral"], rtol=1e-12,
                                       atol=1e-15)
        # the generator is where per-measurement draws would have left it
        assert sim.rng.bit_generator.state == before["rng"].bit_generator.state
        sat_steps.append(record.sat_steps)
    if controller == "backstepping" and not values:
        # saturation, and periods where only some inner steps saturate, were exercised
        counts = np.array(sat_steps)
        assert ((counts > 0) & (counts < sim.cfg.inner_steps)).any() and counts.max() > 0


# ---------------------------------------------------------------------------------------------
# Golden run (regression)
# ---------------------------------------------------------------------------------------------

# Every value that shapes the run is pinned here, so that retuning a preset or a default does not
# move the golden. The numbers below were RECORDED from this code (uuv_dash at d3bd611) once the
# independent checks in this suite passed: they guard against unintended changes of the
# arithmetic (order of operations, integrator, allocation, ramping), not against a physics
# oracle. If a deliberate change moves them, re-record and say why in the commit.
GOLDEN_VALUES = {
    "smc.lam": [1.0, 1.0, 1.0, 1.0], "smc.k": [90.0, 110.0, 130.0, 9.0],
    "smc.gamma": [22.5, 27.5, 32.5, 2.25], "smc.feedforward": True, "smc.command_hold": "ramp",
    "backstepping.k": [12.0, 12.0, 12.0], "mpc.sample_time": 0.1, "sim.inner_dt": 0.01,
    "thrusters": {"alpha_deg": 45.0, "lx": 0.35, "ly": 0.22, "f_max": 127.5, "saturate": True},
    "vehicle": {"mass": 60.0, "iz": 5.0, "added_mass": [-30.0, -50.0, -70.0, -4.0],
                "linear_damping": [20.0, 30.0, 40.0, 10.0],
                "quadratic_damping": [150.0, 250.0, 350.0, 40.0]},
    "reference": {"kind": "spiral", "radius": 1.0, "omega": 0.5, "climb_rate": 0.1},
    "initial_state": {"eta": [1.0, 0.0, 0.0, 0.0], "nu": [0.0, 0.0, 0.0, 0.0]},
}
GOLDEN_ETA_2S = [0.8486561899068495, -0.5944353087897234, 0.19995814812915647,
                 1.0249772818849145]
GOLDEN_NU_2S = [0.4564912335038513, -0.05101958105951368, 0.09999465068902239,
                0.5378399498504239]


def test_golden_backstepping_spiral_2s() -> None:
    cfg = config.with_values(config.RunConfig(), GOLDEN_VALUES)
    records = Simulation(cfg, "backstepping").run(2.0)
    assert len(records) == 20
    np.testing.assert_allclose(records[-1].eta, GOLDEN_ETA_2S, rtol=0, atol=1e-9)
    np.testing.assert_allclose(records[-1].nu, GOLDEN_NU_2S, rtol=0, atol=1e-9)
    # sanity, independent of the recording: 2 s in, it is closing on the reference point
    eta_d = [np.sin(1.0), -np.cos(1.0), 0.2, 1.0]
    assert np.linalg.norm(records[-1].eta[:3] - eta_d[:3]) < 0.06 < np.linalg.norm(
        np.array([1.0, 0.0, 0.0]) - [0.0, -1.0, 0.0])



@pytest.mark.parametrize("controller", ["mpc-smc", "backstepping", "pid"])
def test_limits_active_flags_the_bounds_that_hold_the_command(spiral_cfg: RunConfig,
                                                              controller: str) -> None:
    """StepRecord.limits_active against the limits themselves: row 1 is set exactly when the
    command's change sits on the rate limit, row 0 when the command sits on its limit."""
    cfg = config.with_values(spiral_cfg, {"limits.dnu_max": (0.05,) * 4,
                                          "limits.dnu_min": (-0.05,) * 4,
                                          "limits.nu_max": (0.6, 2.0, 2.0, 2.0)})
    records = Simulation(cfg, controller).run(6.0)
    flags = np.array([r.limits_active for r in records])
    assert flags.shape == (len(records), 2, 4) and flags.dtype == bool
    if controller != "mpc-smc":
        assert not flags.any()  # the baselines have no limits
        return
    lim = cfg.limits
    dnu, cmd = np.array([r.dnu_cmd for r in records]), np.array([r.nu_cmd for r in records])
    at_rate = np.minimum(np.array(lim.dnu_max) - dnu, dnu - np.array(lim.dnu_min)) <= 1e-7
    at_abs = np.minimum(np.array(lim.nu_max) - cmd, cmd - np.array(lim.nu_min)) <= 1e-7
    np.testing.assert_array_equal(flags[:, 1], at_rate)
    np.testing.assert_array_equal(flags[:, 0], at_abs)
    assert at_rate[:, 0].sum() >= 3 and at_abs[:, 0].sum() >= 3  # both really happen


def test_the_period_kernel_takes_its_bundles_fields_by_name() -> None:
    """The compiled kernel's positional parameters are the bundles' fields, in their order and
    under their names; its results, PeriodState's and then the rest of PeriodOutput's."""
    import inspect

    from support import NU_ARG

    from uuv_dash import sim as sim_module
    from uuv_dash.period import period_kernel, period_row

    params = list(inspect.signature(sim_module._period_steps.py_func).parameters)
    assert params == [*sim_module.PeriodState._fields, *sim_module.PeriodInput._fields,
                      *sim_module.PeriodParams._fields]
    # and the qp allocation's Python loop, which stands in for it, takes the same
    assert list(inspect.signature(Simulation._period_qp).parameters)[1:] == params
    # the simulator's record-row kernel: the row and the reference first, then the same
    # fields but dnu (it forms cmd - prev_cmd itself)
    row_params = list(inspect.signature(period_row.py_func).parameters)
    assert row_params == ["rows", "row", "t", "eta_d", "nu_d", "ref_row",
                          *[p for p in params if p != "dnu"]]
    assert row_params[NU_ARG] == "nu"
    sim = Simulation(config.with_values(RunConfig(), {"sim.duration": 0.1}), "backstepping")
    st = sim.smc_state
    state = sim_module.PeriodState(sim.eta, sim.nu, st.sigma1, st.sigma2, st.tau_est,
                                   np.zeros(4), False)
    cmd = np.array([0.5, 0.0, 0.1, 0.0])
    rows = np.zeros((0, 4))
    plant_rows = sim._plant_rows(sim.cfg.inner_steps, sim.cfg.sim.inner_dt)
    inputs = sim_module.PeriodInput(sim.eta, sim.nu, rows, rows, rows, rows, np.zeros(4), cmd,
                                    cmd, plant_rows[2], plant_rows[3], plant_rows[1],
                                    plant_rows[0])
    out = period_kernel(state, inputs, sim._params)
    assert isinstance(out.state, sim_module.PeriodState) and out.state.saturated in (True, False)
    np.testing.assert_array_equal(state.eta, sim.eta)  # the inputs are not changed
    assert out.state.nu[0] > 0.0 and out.s.shape == (4,) and out.sat_steps.shape == (5,)
    assert np.all(np.isfinite(out.tau_sum)) and out.peak.shape == (5,)


def test_simulation_runs_a_controller_with_its_overrides(spiral_cfg: RunConfig) -> None:
    """A comparison run of backstepping on a config with backstepping overrides is the run of
    the overridden config (the dashboard's ghost and ``run --controller`` agree), and the
    MPC-SMC run of the same config ignores them."""
    short = config.with_values(spiral_cfg, {"sim.duration": 2.0})
    cfg = config.with_values(short, {"controller_overrides": [
        "backstepping:backstepping.k=[4, 4, 4]", "backstepping:smc.k=[2, 2, 2, 2]"]})
    ghost = Simulation(cfg, "backstepping")
    assert ghost.cfg is cfg and ghost.run_cfg.backstepping.k == (4.0,) * 3
    got = ghost.run()
    want = run_config(config.for_controller(cfg, "backstepping"))
    plain = run_config(short, "backstepping")
    assert np.array_equal(got[-1].eta, want[-1].eta)
    assert not np.array_equal(got[-1].eta, plain[-1].eta)
    assert np.array_equal(run_config(cfg)[-1].eta, run_config(short)[-1].eta)
