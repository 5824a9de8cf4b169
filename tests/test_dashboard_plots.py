"""Plot builders, status text and the scene's pure helpers on synthetic snapshots (no server)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from uuv_dash import config
from uuv_dash.config import RunConfig
from uuv_dash.dashboard import plots
from uuv_dash.dashboard.history import Ring, RunHistory, RunView
from uuv_dash.dashboard.runner import Snapshot
from uuv_dash.dashboard.scene import (
    Trail,
    body_wxyz,
    polyline_segments,
    thrust_colors,
    thruster_arrows,
    to_display,
)
from uuv_dash.dashboard.status import status_markdown
from uuv_dash.sim import Simulation
from uuv_dash.vehicles import hull_box, load_vehicle

N = 50


def run_view(controller: str = "mpc-smc", n: int = N, scale: float = 1.0) -> RunView:
    """A window of n samples with recognisable values (every array distinct)."""
    t = 0.1 * np.arange(1, n + 1)
    ramp = np.linspace(0.0, 1.0, n)[:, None]
    eta = scale * ramp * np.array([1.0, 2.0, 3.0, 0.5])
    eta_d = eta + np.array([0.1, -0.2, 0.3, 0.0])
    eta_d[:, 3] = 3.1
    eta[:, 3] = -3.1  # heading error wraps: 6.2 rad -> 6.2 - 2 pi
    thrust = scale * ramp * np.array([0.2, -0.5, 0.9, 1.3, -0.1])
    error = eta_d - eta
    error[:, 3] = (error[:, 3] + np.pi) % (2 * np.pi) - np.pi
    return RunView(
        controller=controller, t=t, eta=eta, eta_d=eta_d, nu=scale * ramp * [0.4, 0.1, 0.05, 0.2],
        nu_d=np.zeros((n, 4)), nu_cmd=scale * ramp * [0.5, 0.2, 0.1, 0.3],
        dnu_cmd=scale * np.full((n, 4), 0.01) * [1, 2, 3, 4], thrust=thrust, error=error,
        trail=eta[:, :3], predicted=np.zeros((11, 4)), steps=n, solve_p50=1e-4, solve_p95=2e-4,
        solve_max=5e-4, step_p50=6e-4, step_p95=9e-4, status="solved", not_solved=0, failures=0,
        violations=0, peak_thrust=1.3, peak_thruster=3, halted="")


def snapshot(ghost: RunView | None = None, main: RunView | None = None) -> Snapshot:
    cfg = RunConfig()
    return Snapshot(seq=1, run_id=1, cfg=cfg, cfg_version=0, preset="spiral", t=5.0,
                    playing=True, done=False, speed=1.0, rtf=0.98, main=main or run_view(),
                    ghost=ghost, reference_path=np.zeros((600, 3)), halted="")


def by_name(fig) -> dict:
    return {tr.name: tr for tr in fig.data}


def test_thrust_plot_has_five_thrusters_saturation_lines_and_current_demand() -> None:
    snap = snapshot()
    fig = plots.thrust_figure(snap)
    traces = by_name(fig)
    assert [tr.name for tr in fig.data[:5]] == ["T1", "T2", "T3", "T4", "T5"]
    assert len(fig.data) == 14
    np.testing.assert_array_equal(traces["T3"].y, snap.main.thrust[:, 2].astype(np.float32))
    np.testing.assert_array_equal(traces["T3"].x, snap.main.t.astype(np.float32))
    assert traces["T1"].y.dtype == np.float32
    for sign in (1, -1):
        line = traces[f"{sign:+d} saturation"]
        np.testing.assert_array_equal(line.y, [sign, sign])
        np.testing.assert_allclose(line.x, [0.1, 5.0], rtol=1e-6)
    bar = traces["demand now"]
    np.testing.assert_allclose(bar.y, snap.main.thrust[-1], rtol=1e-6)
    assert list(bar.x) == ["T1", "T2", "T3", "T4", "T5"]
    assert bar.marker.color[3] == "rgb(220,30,30)"  # |T4| = 1.3: saturated, red
    assert bar.marker.color[4] == "rgb(40,180,70)"  # |T5| = 0.1: green
    assert all(tr.visible is False for tr in fig.data if tr.name.startswith("ghost"))
    lo, hi = fig.layout.yaxis.range
    assert hi == pytest.approx(1.05 * 1.3) and lo == -hi


def test_comparison_is_overlaid_dashed_with_its_name() -> None:
    fig = plots.thrust_figure(snapshot(ghost=run_view("backstepping", scale=30.0)))
    ghost = fig.data[5]
    assert ghost.name == "T1 (backstepping)" and ghost.visible is True
    assert ghost.line.dash == "dash"
    assert fig.layout.yaxis.range[1] == pytest.approx(3.0)  # capped: the main run stays legible
    vel = by_name(plots.velocity_figure(snapshot(ghost=run_view("pid"))))
    assert vel["u (pid)"].visible is True and vel["u (pid)"].line.dash == "dash"


def test_velocity_plot_has_command_actual_and_limit_band_per_dof() -> None:
    snap = snapshot()
    fig = plots.velocity_figure(snap)
    traces = by_name(fig)
    assert len(fig.data) == 4 * 5
    lim = snap.cfg.limits
    for i, dof in enumerate(("u", "v", "w", "r")):
        np.testing.assert_allclose(traces[f"{dof} cmd"].y, snap.main.nu_cmd[:, i], rtol=1e-6)
        np.testing.assert_allclose(traces[dof].y, snap.main.nu[:, i], rtol=1e-6)
        band = traces[f"{dof} limits"]
        assert band.fill == "toself"
        assert set(band.y.tolist()) == {np.float32(lim.nu_min[i]), np.float32(lim.nu_max[i])}
        np.testing.assert_allclose([min(band.x), max(band.x)], [0.1, 5.0], rtol=1e-6)


def test_jump_plot_shows_command_change_against_its_limits() -> None:
    snap = snapshot()
    traces = by_name(plots.jump_figure(snap))
    np.testing.assert_allclose(traces["r jump"].y, snap.main.dnu_cmd[:, 3], rtol=1e-6)
    band = traces["u limits"].y
    assert min(band) == pytest.approx(snap.cfg.limits.dnu_min[0])
    assert max(band) == pytest.approx(snap.cfg.limits.dnu_max[0])


def test_error_plot_wraps_heading() -> None:
    traces = by_name(plots.error_figure(snapshot()))
    assert [n for n in traces if not n.startswith("ghost")] == ["e_x", "e_y", "e_z", "e_psi"]
    np.testing.assert_allclose(traces["e_psi"].y, 6.2 - 2 * np.pi, rtol=1e-5)
    np.testing.assert_allclose(traces["e_y"].y, -0.2, rtol=1e-5)


def _signals(fig) -> list:
    """The main run's time-series traces (not limits, not the comparison, not the bars)."""
    return [tr for tr in fig.data if tr.type == "scatter" and not tr.uid.startswith("ghost")
            and "limits" not in tr.uid and "saturation" not in tr.uid]


def test_refill_in_place_keeps_the_traces_and_replaces_the_data() -> None:
    for key, (new, frame) in plots.PLOTS.items():
        fig = new()
        plots.fill(fig, frame(snapshot(ghost=run_view("pid"))))
        count = len(fig.data)
        plots.fill(fig, frame(snapshot(main=run_view(n=7))))
        assert len(fig.data) == count, key
        assert {len(tr.x) for tr in _signals(fig)} == {7}, key  # replaced, not appended
        assert all(tr.visible is False for tr in fig.data if tr.uid.startswith("ghost")), key


def test_empty_window_before_the_first_step() -> None:
    for key, (new, frame) in plots.PLOTS.items():
        fig = plots.fill(new(), frame(snapshot(main=run_view(n=0))))
        assert {len(tr.x) for tr in _signals(fig)} == {0}, key


def test_status_reports_time_timing_violations_and_peak_thrust() -> None:
    main = dataclasses.replace(run_view(), violations=3)
    text = status_markdown(snapshot(main=main, ghost=run_view("backstepping")))
    assert "t = 5.0 / 30 s" in text and "0.98x" in text
    assert "0.10 / 0.20 / 0.50" in text  # solve p50 / p95 / max in ms
    assert "0.9% of T: real-time OK" in text
    assert "**3**" in text and "1.30 (T4) **saturated**" in text
    assert "| | mpc-smc | backstepping |" in text


def test_status_names_the_limits_holding_the_command() -> None:
    binding = np.zeros((2, 4))
    assert "| limits holding the command (recent) | none |" in status_markdown(
        snapshot(main=dataclasses.replace(run_view(), limits_binding=binding)))
    binding[1, 0], binding[1, 3], binding[0, 1] = 0.25, 0.5, 0.125
    text = status_markdown(snapshot(main=dataclasses.replace(run_view(), limits_binding=binding)))
    assert "| abs: v 12%; rate: u 25%, r 50% |" in text


def test_history_binding_share_is_the_mean_of_the_recent_flags(spiral_cfg: RunConfig) -> None:
    cfg = config.with_values(spiral_cfg, {"limits.dnu_max": (0.05,) * 4,
                                          "limits.dnu_min": (-0.05,) * 4})
    records = Simulation(cfg).run(4.0)
    history = RunHistory("mpc-smc", timing_window=25)
    for rec in records:
        history.add(rec, cfg, failures=0)
    flags = np.array([r.limits_active for r in records[-25:]], dtype=float)
    view = history.view()
    np.testing.assert_allclose(view.limits_binding, flags.mean(axis=0))
    assert view.limits_binding[1].max() > 0.0 and not view.limits_binding.flags.writeable
    history.clear()
    np.testing.assert_array_equal(history.view().limits_binding, np.zeros((2, 4)))


# --- scene helpers -------------------------------------------------------------------------


def test_display_frame_is_a_proper_rotation_of_ned() -> None:
    np.testing.assert_allclose(to_display([1.0, 2.0, 3.0]), [2.0, 1.0, -3.0])  # ENU, z up
    import viser.transforms as vtf

    for psi, forward in ((0.0, [0, 1, 0]), (np.pi / 2, [1, 0, 0])):
        rot = vtf.SO3(body_wxyz(psi)).as_matrix()
        np.testing.assert_allclose(rot @ [1, 0, 0], forward, atol=1e-12)  # north, then east
        np.testing.assert_allclose(rot @ [0, 0, 1], [0, 0, -1], atol=1e-12)  # body down


def test_thrust_colours_go_green_amber_red() -> None:
    rgb = thrust_colors(np.array([0.0, -0.5, 0.85, 1.0, -3.9, np.nan]))
    assert rgb.dtype == np.uint8
    assert tuple(rgb[0]) == tuple(rgb[1]) == (40, 180, 70)
    assert tuple(rgb[2]) == (255, 170, 0)
    assert tuple(rgb[3]) == tuple(rgb[4]) == (220, 30, 30)
    assert tuple(rgb[5]) == (40, 180, 70)


def test_thruster_arrows_follow_the_force() -> None:
    falcon = RunConfig().vehicle_data
    length = hull_box(falcon)[1][0]  # 0.91 m: arrows in hull lengths
    arrows = thruster_arrows(falcon, np.array([1.0, -1.0, 0.0, 0.5, 1.0]))
    np.testing.assert_allclose(arrows[:, 0], [u.position for u in falcon.units])  # from each
    got = np.linalg.norm(arrows[:, 1] - arrows[:, 0], axis=1)
    np.testing.assert_allclose(got, np.array([0.5, 0.5, 0.02, 0.25, 0.5]) * length)
    c, s = np.cos(np.deg2rad(45.0)), np.sin(np.deg2rad(45.0))
    np.testing.assert_allclose((arrows[0, 1] - arrows[0, 0]) / (0.5 * length), [c, s, 0],
                               atol=1e-12)
    np.testing.assert_allclose((arrows[1, 1] - arrows[1, 0]) / (0.5 * length), [-c, s, 0],
                               atol=1e-12)  # reverse thrust: against the direction
    assert arrows[4, 1, 2] > arrows[4, 0, 2]  # T5 pushing down


def test_eight_thrusters_drawn_at_their_poses_on_a_hull_from_the_data() -> None:
    rov = load_vehicle("bluerov2-heavy")
    centre, size = hull_box(rov)
    np.testing.assert_allclose(size, [0.444, 0.567, 0.178], atol=1e-3)  # maker: .46 .58 .25
    pos = np.array([u.position for u in rov.units])
    assert np.all(np.abs(pos - centre) <= size / 2)  # every thruster inside its hull
    arrows = thruster_arrows(rov, np.array([1.0, 0, 0, 0, 0, 0, 0, -0.5]))
    assert arrows.shape == (8, 2, 3)
    np.testing.assert_allclose(arrows[7, 1] - arrows[7, 0], [0, 0, 0.25 * size[0]])  # up, -T8
    rex = hull_box(load_vehicle("rexrov"))[1]
    assert 2.0 < rex[0] < 2.6 and rex[2] > 1.0  # a work-class ROV: metres, not decimetres


def test_roll_and_pitch_turn_the_drawn_body() -> None:
    import viser.transforms as vtf

    rot = vtf.SO3(body_wxyz(0.0, phi=0.3)).as_matrix()  # roll to starboard about x (north)
    np.testing.assert_allclose(rot @ [1, 0, 0], [0, 1, 0], atol=1e-12)
    np.testing.assert_allclose(rot @ [0, 1, 0], to_display([0, np.cos(0.3), np.sin(0.3)]),
                               atol=1e-12)  # starboard dips down
    rot = vtf.SO3(body_wxyz(0.0, theta=0.2)).as_matrix()  # bow up
    np.testing.assert_allclose(rot @ [1, 0, 0], to_display([np.cos(0.2), 0, -np.sin(0.2)]),
                               atol=1e-12)


def test_polyline_padding_and_dashes() -> None:
    pts = np.array([[0.0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0, 0]])
    seg = polyline_segments(pts, 5)
    assert seg.shape == (5, 2, 3) and seg.dtype == np.float32
    np.testing.assert_array_equal(seg[2], [[2, 0, 0], [3, 0, 0]])
    np.testing.assert_array_equal(seg[3:], np.full((2, 2, 3), [3, 0, 0]))
    dashed = polyline_segments(pts, 5, dashed=True)
    np.testing.assert_array_equal(dashed[1], [[2, 0, 0], [3, 0, 0]])


class _FakeHandle:
    def __init__(self, points: np.ndarray) -> None:
        self.points, self.visible, self.removed = points, True, False

    def remove(self) -> None:
        self.removed = True


class _FakeScene:
    def __init__(self) -> None:
        self.added = 0

    def add_line_segments(self, name, points, colors, **kwargs) -> _FakeHandle:
        self.added += 1
        return _FakeHandle(points)


def test_trail_sends_only_the_newest_chunk_and_drops_old_ones() -> None:
    scene = _FakeScene()
    trail = Trail(scene, "/t", (0, 0, 0), 1.0, chunk=4)  # type: ignore[arg-type]
    path = np.arange(300.0).reshape(100, 3)
    trail.update(path[:9], 9, run_id=1)  # points 0..8: chunks 0 (0..4) and 1 (4..8), complete
    assert sorted(trail.chunks) == [0, 1] and trail.complete == {0, 1}
    first = trail.chunks[0]
    before = first.points.copy()
    trail.update(path[:11], 11, run_id=1)  # chunk 2 starts; 0 and 1 are not sent again
    np.testing.assert_array_equal(first.points, before)
    assert sorted(trail.chunks) == [0, 1, 2] and scene.added == 3
    trail.update(path[40:50], 50, run_id=1)  # a ring of 10: old chunks removed
    assert min(trail.chunks) >= 9 and first.removed
    trail.update(path[:2], 2, run_id=2)  # a reset clears everything
    assert sorted(trail.chunks) == [0]


def test_ring_keeps_the_newest_rows_oldest_first() -> None:
    ring = Ring(3, 1)
    for i in range(5):
        ring.append(np.array([float(i)]))
    out = ring.array()
    np.testing.assert_array_equal(out[:, 0], [2, 3, 4])
    assert not out.flags.writeable


def test_decimate_keeps_every_peak_the_span_and_the_order() -> None:
    t = 0.05 * np.arange(72_000)  # an hour at 20 Hz
    y = np.sin(0.3 * t)
    y[12_345], y[40_000], y[7] = 9.0, -7.0, np.nan  # a one-sample jump each way, and a gap
    td, yd = plots.decimate(t, y)
    assert 2 < len(td) <= plots.OVERLAY_POINTS
    assert np.nanmax(yd) == 9.0 and np.nanmin(yd) == -7.0
    assert td[0] == t[0] and td[-1] == t[-1]
    assert np.all(np.diff(td) >= 0)
    assert set(td) <= set(t)  # samples of the signal, none made up
    np.testing.assert_array_equal(yd, y[np.searchsorted(t, td)])
    for k in (2, 999, 1000):  # short signals pass unchanged
        tk, yk = plots.decimate(t[:k], y[:k])
        np.testing.assert_array_equal(tk, t[:k])
        np.testing.assert_array_equal(yk, y[:k])
    for k in (1001, 1500, 2999, 72_001 - 1):
        assert len(plots.decimate(t[:k], y[:k])[0]) <= plots.OVERLAY_POINTS
