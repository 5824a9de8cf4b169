"""Logged trajectories (``uuv_dash.trajectory``) and the reference that follows them
(``reference.Recorded``): CSV and recording files, the named errors of bad ones."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from uuv_dash import config
from uuv_dash.recording.writer import record_run
from uuv_dash.reference import Recorded, Spiral
from uuv_dash.sim import Simulation
from uuv_dash.trajectory import Trajectory, TrajectoryError, load_trajectory

ROOT = Path(__file__).resolve().parents[1]


def write(tmp_path: Path, text: str, name: str = "log.csv") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def test_the_hermite_reference_reproduces_a_smooth_path_between_samples() -> None:
    spiral = Spiral(config.SpiralReference())
    t = np.arange(0.0, 30.0 + 1e-9, 0.2)
    ref = Recorded(Trajectory(t, *spiral.sample(t)))
    tt = np.linspace(0.0, 30.0, 997)
    (e1, d1), (e2, d2) = spiral.sample(tt), ref.sample(tt)
    assert np.abs(e2 - e1).max() < 1e-6  # cubic between 0.2 s samples
    assert np.abs(d2 - d1).max() < 1e-5
    np.testing.assert_array_equal(ref.sample(t)[0], spiral.sample(t)[0])  # through the samples
    eta, eta_dot = ref.sample(np.array([-1.0, 31.0]))  # at rest at the ends
    np.testing.assert_array_equal(eta, [spiral.sample(np.array([0.0]))[0][0],
                                        spiral.sample(np.array([30.0]))[0][0]])
    assert (eta_dot == 0.0).all() and ref.duration == 30.0


def test_the_shipped_log_reads_with_differentiated_rates() -> None:
    traj = load_trajectory(ROOT / "presets" / "spiral-log.csv")
    assert len(traj.t) == 151 and traj.t[0] == 0.0 and traj.t[-1] == 30.0
    # the logged heading is wrapped into (-pi, pi]: unwrapped, it grows as 0.4 t
    np.testing.assert_allclose(traj.eta[:, 3], 0.4 * traj.t, atol=1e-4)
    np.testing.assert_allclose(traj.eta_dot[1:-1, 3], 0.4, atol=2e-3)
    speed = np.hypot(traj.eta_dot[1:-1, 0], traj.eta_dot[1:-1, 1])
    np.testing.assert_allclose(speed, 1.5 * 0.4, rtol=5e-3)  # R w


def test_given_rates_are_used_and_times_count_from_the_first_row(tmp_path: Path) -> None:
    p = write(tmp_path, "t,x,y,z,psi,x_dot,y_dot,z_dot,psi_dot\n"
                        "10,0,0,1,0,1,0,0,0\n11,1,0,1,0,1,0,0,0\n12,2,0,1,0,1,0,0,0\n")
    traj = load_trajectory(p)
    np.testing.assert_array_equal(traj.t, [0.0, 1.0, 2.0])
    np.testing.assert_array_equal(traj.eta_dot[:, 0], [1.0, 1.0, 1.0])


@pytest.mark.parametrize(("text", "expected"), [
    ("", "empty file"),
    ("t,x,y,z\n0,0,0,0\n1,1,0,0\n", "line 1: missing column(s) psi"),
    ("t,x,y,z,psi,x_dot\n0,0,0,0,0,1\n1,1,0,0,0,1\n", "missing y_dot, z_dot, psi_dot"),
    ("t,x,y,z,psi\n0,0,0,0,0\n1,one,0,0,0\n", "line 3: x is not a number: 'one'"),
    ("t,x,y,z,psi\n0,0,0,0,0\n1,nan,0,0,0\n", "line 3: x is not finite"),
    ("t,x,y,z,psi\n0,0,0,0,0\n1,1,0,0\n", "line 3: 4 fields, the header has 5"),
    ("t,x,y,z,psi\n0,0,0,0,0\n", "needs at least 2 rows of samples, got 1"),
    ("t,x,y,z,psi\n0,0,0,0,0\n1,1,0,0,0\n1,2,0,0,0\n",
     "time must increase strictly; sample 3 has t = 1.0 after t = 1.0"),
])
def test_a_bad_csv_gives_a_named_error(tmp_path: Path, text: str, expected: str) -> None:
    p = write(tmp_path, text)
    with pytest.raises(TrajectoryError) as err:
        load_trajectory(p)
    assert str(err.value).startswith(f"{p}: ") and expected in str(err.value)


def test_missing_binary_and_cut_files(tmp_path: Path, spiral_cfg: config.RunConfig) -> None:
    with pytest.raises(TrajectoryError, match="cannot be read"):
        load_trajectory(tmp_path / "nothing.csv")
    with pytest.raises(TrajectoryError, match="not a text CSV"):
        load_trajectory(_binary(tmp_path))
    cfg = config.with_values(spiral_cfg, {"sim.duration": 1.0})
    record_run(tmp_path / "run.mcap", cfg, Simulation(cfg).run())
    data = (tmp_path / "run.mcap").read_bytes()
    (tmp_path / "cut.mcap").write_bytes(data[: len(data) // 2])
    with pytest.raises(TrajectoryError, match=r"cut\.mcap: not a readable uuv-dash recording"):
        load_trajectory(tmp_path / "cut.mcap")


def _binary(tmp_path: Path) -> Path:
    p = tmp_path / "bin.csv"
    p.write_bytes(b"\xff\xfe\x00\x89PNG")
    return p


def test_a_recording_gives_the_vehicles_path_from_its_initial_state(
        tmp_path: Path, spiral_cfg: config.RunConfig) -> None:
    cfg = config.with_values(spiral_cfg, {"sim.duration": 3.0})
    records = Simulation(cfg).run()
    record_run(tmp_path / "run.mcap", cfg, records)
    traj = load_trajectory(tmp_path / "run.mcap")
    assert len(traj.t) == len(records) + 1 and traj.t[0] == 0.0
    np.testing.assert_array_equal(traj.eta[0], cfg.initial_state.eta)
    np.testing.assert_array_equal(traj.eta[1:], [r.eta for r in records])
    # eta_dot = J(psi) nu: the rates agree with the poses' own differences
    mid = (traj.eta[2:, :3] - traj.eta[:-2, :3]) / (traj.t[2:] - traj.t[:-2])[:, None]
    np.testing.assert_allclose(traj.eta_dot[1:-1, :3], mid, atol=0.05)


def test_the_recorded_kind_in_a_config(tmp_path: Path) -> None:
    cfg = config.with_values(config.RunConfig(), {
        "reference": {"kind": "recorded", "path": "spiral-log.csv"}})  # found in the presets
    assert config.loads(config.dumps(cfg)) == cfg
    bad = write(tmp_path, "t,x,y,z,psi\n0,0,0,0,0\n0,1,0,0,0\n")
    with pytest.raises(config.ConfigError) as err:
        config.with_values(cfg, {"reference.path": str(bad)})
    assert str(err.value) == (f"reference.path: {bad}: time must increase strictly; sample 2 "
                              f"has t = 0.0 after t = 0.0")
    with pytest.raises(config.ConfigError, match=r"reference\.path: nowhere\.csv: cannot be read"):
        config.with_values(cfg, {"reference.path": "nowhere.csv"})


def test_the_cli_names_a_bad_log(tmp_path: Path) -> None:
    from support import run_cli

    bad = write(tmp_path, "t,x,y,psi\n0,0,0,0\n1,1,0,0\n")
    code, out, err = run_cli(["run", "spiral-recorded", "--set", f'reference.path="{bad}"'])
    assert code == 2 and out == ""
    assert err == f"error: spiral-recorded: reference.path: {bad}: line 1: missing column(s) z " \
                  f"(needs t, x, y, z, psi)\n"


def position_error_after(records: list, t0: float) -> np.ndarray:
    return np.array([np.linalg.norm(r.eta[:3] - r.eta_d[:3]) for r in records if r.t >= t0])


def test_the_recorded_preset_tracks_the_shipped_log() -> None:
    cfg = config.load(str(ROOT / "presets" / "spiral-recorded.json"))
    assert cfg.reference == config.RecordedReference(path="spiral-log.csv")
    records = Simulation(cfg).run()
    assert records[-1].t == pytest.approx(30.0)
    log = np.loadtxt(ROOT / "presets" / "spiral-log.csv", delimiter=",", skiprows=1)
    at = {round(r.t, 6): r for r in records}
    checked = 0
    for t, x, y, z, _psi, _ in log:
        r = at.get(round(t, 6))
        if r is None:
            continue
        np.testing.assert_allclose(r.eta_d[:3], [x, y, z], atol=1e-12)  # through the samples
        # After the start's transient, within 5 mm of the log; in the last second the MPC
        # already sees (over its 1 s horizon) that the log ends and slows down.
        if 8.0 <= t <= 29.0:
            assert np.linalg.norm(r.eta[:3] - [x, y, z]) < 0.005, t
            checked += 1
    assert checked == 106  # every log sample from 8 s to 29 s


def test_a_recorded_run_is_the_reference_of_a_new_one(tmp_path: Path,
                                                      spiral_cfg: config.RunConfig) -> None:
    first = config.with_values(spiral_cfg, {"sim.duration": 20.0})
    records = Simulation(first).run()
    record_run(tmp_path / "first.mcap", first, records)
    # the second vehicle follows the path the first one took, from the same start
    second = config.with_values(first, {
        "reference": {"kind": "recorded", "path": str(tmp_path / "first.mcap")}})
    again = Simulation(second).run()
    assert len(again) == len(records)
    for old, new in zip(records, again, strict=True):
        np.testing.assert_allclose(new.eta_d, old.eta, atol=1e-9)  # the reference is the log
    # The first run's start (from 1.4 m off the spiral) is a sharp manoeuvre that the second
    # run follows with up to 0.3 m of error; once the path is the spiral again it is within
    # 5 mm of where the first vehicle went (up to the last second, where the end is in sight).
    err = position_error_after([r for r in again if r.t <= 19.0], 12.0)
    assert err.max() < 0.005, err.max()
