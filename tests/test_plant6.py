"""Physics oracles of the 6-DOF plant, each built without the plant's code: energy, the
skew-symmetry of C, the roll period from the metacentric height, the 4-DOF plant as a special
case, and a trajectory against scipy's solve_ivp on an equation written out here."""

from __future__ import annotations

import copy

import numpy as np
import pytest
from oracles import plant_step
from scipy.integrate import solve_ivp
from scipy.spatial.transform import Rotation

from uuv_dash.config import VehicleConfig
from uuv_dash.plant6 import Plant6
from uuv_dash.vehicle import VehicleModel
from uuv_dash.vehicles import from_dict, load_vehicle


def variant(name: str, **body: object) -> object:
    """A shipped vehicle with some of its ``vehicle`` fields replaced."""
    doc = copy.deepcopy(load_vehicle(name).to_dict())
    doc["vehicle"].update(body)
    if "buoyancy" in body:
        doc["vehicle"].pop("volume", None)
    return from_dict(doc)


def skew(a: np.ndarray) -> np.ndarray:
    return np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]], dtype=float)


def rigid_mass(doc: dict) -> np.ndarray:
    """M_RB about the CO written from the document's numbers (Fossen eq. 3.44)."""
    m, rg = doc["mass"], np.array(doc["cg"], dtype=float)
    inertia = np.array(doc["inertia"], dtype=float)
    ib = np.diag(inertia) if inertia.ndim == 1 else inertia
    return np.block([[m * np.eye(3), -m * skew(rg)], [m * skew(rg), ib]])


def added_mass(doc: dict) -> np.ndarray:
    a = np.array(doc["added_mass"], dtype=float)
    return -(np.diag(a) if a.ndim == 1 else a)


@pytest.mark.parametrize("name", ["rexrov", "bluerov2-heavy"])
def test_kinetic_energy_is_conserved_without_damping_restoring_and_thrust(name: str) -> None:
    rg = [0.02, -0.01, 0.05]
    v = variant(name, linear_damping=[0.0] * 6, quadratic_damping=[0.0] * 6, cg=rg, cb=rg,
                buoyancy=load_vehicle(name).weight)
    doc = v.to_dict()["vehicle"]
    M = rigid_mass(doc) + added_mass(doc)
    plant = Plant6(v)
    rng = np.random.default_rng(3)
    eta, nu, f = np.zeros(6), rng.normal(0.0, 0.4, 6), np.zeros(v.n_thrusters)
    energy0 = 0.5 * nu @ M @ nu
    worst = 0.0
    for _ in range(2000):  # 20 s at 0.01 s
        eta, nu, f = plant.step(eta, nu, f, np.zeros(v.n_thrusters), 0.01)
        worst = max(worst, abs(0.5 * nu @ M @ nu - energy0) / energy0)
    assert np.abs(nu).max() > 0.05  # still moving, the energy sloshes between the DOFs
    assert worst < 1e-6


@pytest.mark.parametrize("name", ["rexrov", "bluerov2-heavy", "falcon"])
def test_coriolis_does_no_work(name: str) -> None:
    v = variant(name, cg=[0.03, -0.02, 0.04])
    plant = Plant6(v)
    rng = np.random.default_rng(7)
    for _ in range(50):
        nu = rng.normal(0.0, 1.0, 6)
        c_rb = plant.coriolis_force(nu, np.zeros(6))
        c_a = plant.coriolis_force(np.zeros(6), nu)
        assert np.linalg.norm(c_rb) > 0 and np.linalg.norm(c_a) > 0
        scale = np.linalg.norm(nu) * (np.linalg.norm(c_rb) + np.linalg.norm(c_a))
        assert abs(nu @ c_rb) < 1e-13 * scale
        assert abs(nu @ c_a) < 1e-13 * scale


def test_roll_period_of_the_bluerov2_heavy() -> None:
    v = load_vehicle("bluerov2-heavy")
    buoyancy = 1000.0 * 9.82 * 0.0134  # rho g V, von Benzon 2022 Table A1
    expected = np.sqrt(buoyancy * 0.01 / (0.26 + 0.189))  # B * BG / (Ix + K_pdot)
    assert expected == pytest.approx(1.71, abs=0.005)
    plant = Plant6(v)
    eta, nu, f = np.array([0, 0, 0, 0.03, 0, 0.0]), np.zeros(6), np.zeros(8)
    dt, phi = 0.002, [0.03]
    for _ in range(7500):  # 15 s
        eta, nu, f = plant.step(eta, nu, f, np.zeros(8), dt)
        phi.append(eta[3])
    phi_a = np.array(phi)
    i = np.where(np.sign(phi_a[:-1]) != np.sign(phi_a[1:]))[0]
    crossings = (i + phi_a[i] / (phi_a[i] - phi_a[i + 1])) * dt  # linear interpolation
    assert len(crossings) >= 6
    omega = np.pi / np.mean(np.diff(crossings))
    assert omega == pytest.approx(expected, rel=0.02)


def test_six_dof_with_roll_pitch_held_and_no_coriolis_is_the_four_dof_plant() -> None:
    four = VehicleModel.from_config(VehicleConfig())
    six = Plant6(load_vehicle("falcon"), coriolis=False, hold=(3, 4))
    rng = np.random.default_rng(11)
    eta4, nu4 = np.array([1.0, -2.0, 3.0, 0.4]), np.array([0.3, -0.1, 0.2, 0.1])
    eta6, nu6 = np.insert(eta4, 3, [0.0, 0.0]), np.insert(nu4, 3, [0.0, 0.0])
    f = np.zeros(5)
    for _ in range(300):
        tau = rng.normal(0.0, [80, 80, 60, 20])
        eta4, nu4 = plant_step(four, eta4, nu4, tau, 0.01)
        tau6 = np.array([tau[0], tau[1], tau[2], 0.0, 0.0, tau[3]])
        eta6, nu6, f = six.step(eta6, nu6, f, np.zeros(5), 0.01, tau_d=tau6)
    assert eta6[3] == 0.0 and eta6[4] == 0.0 and nu6[3] == 0.0 and nu6[4] == 0.0
    np.testing.assert_allclose(eta6[[0, 1, 2, 5]], eta4, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(nu6[[0, 1, 2, 5]], nu4, rtol=1e-12, atol=1e-12)


def reference_rhs(doc: dict, units: list[dict], f_cmd: np.ndarray, current: np.ndarray):
    """d/dt [eta; nu; f] written from Fossen 2021 independently of the plant: the rigid body's
    Coriolis in its velocity-independent-of-linear-velocity form (eq. 3.57), added mass from
    Kirchhoff's equations, restoring forces as vectors, kinematics from scipy's rotation."""
    m = doc["mass"]
    rg, rb = np.array(doc["cg"], dtype=float), np.array(doc["cb"], dtype=float)
    ib = rigid_mass(doc)[3:, 3:]
    m_rb, m_a = rigid_mass(doc), added_mass(doc)
    M = m_rb + m_a
    weight, buoy = m * doc["gravity"], doc["buoyancy"]
    lin, quad = np.array(doc["linear_damping"]), np.array(doc["quadratic_damping"])
    B = np.array([np.r_[u["direction"], np.cross(u["position"], u["direction"])]
                  for u in units]).T
    tc = np.array([u["time_constant"] for u in units])

    def rhs(_t: float, s: np.ndarray) -> np.ndarray:
        eta, nu, f = s[:6], s[6:12], s[12:]
        rot = Rotation.from_euler("ZYX", [eta[5], eta[4], eta[3]]).as_matrix()
        phi, th = eta[3], eta[4]
        tmat = np.array([[1, np.sin(phi) * np.tan(th), np.cos(phi) * np.tan(th)],
                         [0, np.cos(phi), -np.sin(phi)],
                         [0, np.sin(phi) / np.cos(th), np.cos(phi) / np.cos(th)]])
        v, w = nu[:3], nu[3:]
        vc = rot.T @ current
        nu_r = nu - np.r_[vc, 0, 0, 0]
        c_rb = np.block([[m * skew(w), -m * skew(w) @ skew(rg)],
                         [m * skew(rg) @ skew(w), -skew(ib @ w)]]) @ nu
        pa = m_a @ nu_r  # Kirchhoff: d/dt dT/dv + w x dT/dv = F, ... + v x dT/dv = Moment
        c_a = np.r_[np.cross(nu_r[3:], pa[:3]),
                    np.cross(nu_r[3:], pa[3:]) + np.cross(nu_r[:3], pa[:3])]
        f_g, f_b = rot.T @ [0, 0, weight], -(rot.T @ [0, 0, buoy])
        g = -np.r_[f_g + f_b, np.cross(rg, f_g) + np.cross(rb, f_b)]
        damping = (lin + quad * np.abs(nu_r)) * nu_r
        turning = m_a @ np.r_[np.cross(w, vc), 0, 0, 0]  # M_A d/dt(nu - nu_r)
        tau = B @ f
        nu_dot = np.linalg.solve(M, tau - c_rb - c_a - damping - g - turning)
        return np.r_[rot @ v, tmat @ w, nu_dot, (f_cmd - f) / tc]

    return rhs


def test_trajectory_matches_solve_ivp_on_an_independent_equation() -> None:
    v = variant("bluerov2-heavy", cg=[0.01, -0.005, 0.02], inertia=[[0.26, 0.01, -0.02],
                                                                    [0.01, 0.23, 0.005],
                                                                    [-0.02, 0.005, 0.37]])
    doc = v.to_dict()
    units = doc["thrusters"]["units"]
    f_cmd = np.array([20.0, -5.0, 12.0, 8.0, -15.0, 10.0, -6.0, 18.0])
    current = np.array([0.2, -0.1, 0.05])
    eta0 = np.array([0.5, -0.3, 1.0, 0.2, -0.15, 0.7])
    nu0 = np.array([0.2, 0.1, -0.05, 0.3, -0.2, 0.25])
    f0 = np.zeros(8)
    sol = solve_ivp(reference_rhs(doc["vehicle"], units, f_cmd, current), (0.0, 4.0),
                    np.r_[eta0, nu0, f0], method="DOP853", rtol=1e-11, atol=1e-12)
    assert sol.success
    plant = Plant6(v)
    eta, nu, f = eta0, nu0, f0
    for _ in range(2000):  # 4 s at 2 ms (a tenth of the lag's time constant)
        eta, nu, f = plant.step(eta, nu, f, f_cmd, 0.002, current=current)
    ref = sol.y[:, -1]
    assert np.abs(eta - ref[:6]).max() > 0.0  # a trajectory that went somewhere:
    assert np.abs(eta - eta0).max() > 0.5
    np.testing.assert_allclose(eta, ref[:6], atol=1e-7)
    np.testing.assert_allclose(nu, ref[6:12], atol=1e-7)
    np.testing.assert_allclose(f, ref[12:], atol=1e-7)


def test_thruster_without_lag_gives_its_command_at_once() -> None:
    v = variant("falcon")
    plant = Plant6(v)
    f_cmd = np.array([10.0, -20.0, 30.0, 0.0, 40.0])
    _, nu, f = plant.step(np.zeros(6), np.zeros(6), np.zeros(5), f_cmd, 0.01)
    assert np.array_equal(f, f_cmd)
    assert nu[2] > 0.0  # T5 pushes down (+Z)
