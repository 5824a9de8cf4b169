"""Replay and live recording in the dashboard, without a browser: a recording's snapshot at
time t is what the live run showed at t; the replay clock; the Record toggle's recorder."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from support import run_cli

from uuv_dash import config
from uuv_dash.dashboard.history import RunHistory
from uuv_dash.dashboard.replay import ReplayClock, ReplayData
from uuv_dash.dashboard.replay_panel import LiveRecorder
from uuv_dash.metrics import json_safe, metrics
from uuv_dash.recording.reader import RecordingError, read_recording
from uuv_dash.recording.writer import record_run
from uuv_dash.records import arrays_csv, records_csv
from uuv_dash.sim import Simulation


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory, spiral_cfg: config.RunConfig
             ) -> tuple[config.RunConfig, list, Path]:
    cfg = config.with_values(spiral_cfg, {"sim.duration": 3.0})
    records = Simulation(cfg).run()
    path = tmp_path_factory.mktemp("replay") / "run.mcap"
    record_run(path, cfg, records, json_safe(metrics(records, cfg)))
    return cfg, records, path


@pytest.mark.parametrize("k", [0, 9, 29])
def test_the_replay_at_t_is_what_the_live_run_showed_at_t(
        recorded: tuple[config.RunConfig, list, Path], k: int) -> None:
    cfg, records, path = recorded
    data = ReplayData(path)
    assert data.cfg == cfg and len(data.t) == 30 and data.duration == pytest.approx(3.0)
    history = RunHistory(cfg.controller, window=300)
    history.clear(np.asarray(cfg.initial_state.eta))
    for rec in records[: k + 1]:
        history.add(rec, cfg, 0)
    live = history.view()
    replay = data.view(float(records[k].t))
    assert replay.steps == live.steps == k + 1
    for name in ("t", "eta", "eta_d", "nu", "nu_d", "nu_cmd", "dnu_cmd", "thrust", "error",
                 "trail", "tau", "tau_delivered"):
        np.testing.assert_array_equal(getattr(replay, name), getattr(live, name), err_msg=name)
    # the MPC's predicted path, read back from the recording's scene, which draws it to the
    # millimetre (scene.PREDICTION_DECIMALS)
    assert replay.predicted.shape == live.predicted[:, :3].shape
    np.testing.assert_allclose(replay.predicted, live.predicted[:, :3], rtol=0, atol=5e-4)
    assert replay.status == live.status
    assert replay.peak_thrust == live.peak_thrust and replay.peak_thruster == live.peak_thruster
    # between two periods the replay shows the earlier one; before the first, nothing
    assert data.view(float(records[k].t) + 0.05).steps == k + 1
    assert data.view(0.05).steps == 0
    snap = data.snapshot(float(records[k].t), seq=-5, playing=True, speed=2.0)
    assert snap.ghost is None and snap.cfg == cfg and snap.t == records[k].t
    # The replay's own plots show the whole window around t (all 30 periods here) with the
    # cursor at t; cut at the cursor, it is the run as it stood.
    around = snap.main
    assert around.now == k and len(around.t) == 30
    np.testing.assert_array_equal(around.t, data.t)
    np.testing.assert_array_equal(around.eta_now, records[k].eta)
    np.testing.assert_array_equal(around.thrust_now, records[k].thrust)
    assert replay.now is None  # the comparison ghost's view ends at t
    past = around.past()
    assert past.now is None
    for name in ("t", "eta", "nu_cmd", "thrust", "error", "trail", "tau"):
        np.testing.assert_array_equal(getattr(past, name), getattr(replay, name), err_msg=name)
    np.testing.assert_array_equal(snap.reference_path, [r.eta_d[:3] for r in records])


def test_the_replay_clock_plays_at_its_speed_and_stops_at_the_end() -> None:
    clock = ReplayClock(3.0, speed=2.0)
    assert clock.tick(10.0) == 0.0  # paused: stays
    clock.play()
    clock.tick(10.0)
    assert clock.tick(10.5) == pytest.approx(1.0)
    clock.seek(-4.0)
    assert clock.t == 0.0
    clock.tick(11.0)
    assert clock.tick(13.0) == 3.0 and not clock.playing  # 4 s of replay capped at the end
    clock.play()
    assert clock.t == 0.0 and clock.playing  # again from the start


def test_a_bad_recording_is_refused_with_one_line(tmp_path: Path,
                                                  recorded: tuple[config.RunConfig, list, Path]
                                                  ) -> None:
    bad = tmp_path / "cut.mcap"
    bad.write_bytes(recorded[2].read_bytes()[:3000])
    with pytest.raises(RecordingError, match="cut short or corrupt"):
        ReplayData(bad)
    code, _, err = run_cli(["dash", "--replay", str(bad), "--port", "0"])
    assert code == 2
    assert err.strip().count("\n") == 0 and "error: --replay:" in err and "cut.mcap" in err


def test_the_record_toggle_writes_the_live_run_and_its_changes(
        spiral_cfg: config.RunConfig, tmp_path: Path) -> None:
    cfg = config.with_values(spiral_cfg, {"sim.duration": 2.0})
    sim = Simulation(cfg)
    recorder = LiveRecorder()
    recorder.period(sim.step(), sim.cfg)  # not recording yet: ignored
    target = tmp_path / "out" / "live.mcap"
    recorder.start(str(target))
    kept = []
    for k in range(12):
        if k == 5:
            sim.set_config(config.with_values(sim.cfg, {"smc.lam": [2.0, 2.0, 2.0, 2.0]}))
        rec = sim.step()
        recorder.period(rec, sim.cfg)
        kept.append(rec)
    sim.reset()
    recorder.period(sim.step(), sim.cfg)  # time went back: the recording is finished
    done, errors = recorder.take_finished()
    assert errors == [] and [(n, d, p) for n, d, p in done] == [("live.mcap", None, target)]
    back = read_recording(target)
    assert arrays_csv(back.arrays) == records_csv(kept)
    assert [(c.t, c.change) for c in back.configs] == [(0.0, "start"), (kept[4].t, "hot")]
    assert back.config == config.to_dict(cfg)
    # without a path: into memory, offered as a download
    recorder.start("")
    for _ in range(3):
        recorder.period(sim.step(), sim.cfg)
    recorder.stop()
    (done, errors), = [recorder.take_finished()]
    (name, data, path), = done
    assert path is None and name.endswith(".mcap") and data is not None
    memory = tmp_path / "memory.mcap"
    memory.write_bytes(data)
    assert len(read_recording(memory)) == 3


def test_a_recording_that_cannot_be_written_stops_with_a_reason(
        spiral_cfg: config.RunConfig, tmp_path: Path) -> None:
    (tmp_path / "file").write_text("")
    recorder = LiveRecorder()
    recorder.start(str(tmp_path / "file" / "x.mcap"))  # a folder that is a file
    sim = Simulation(spiral_cfg)
    recorder.period(sim.step(), sim.cfg)  # must not raise in the simulation thread
    done, errors = recorder.take_finished()
    assert done == [] and len(errors) == 1 and "file" in errors[0]
    recorder.period(sim.step(), sim.cfg)  # stopped: nothing more
    assert recorder.take_finished() == ([], [])


def test_a_recording_as_the_comparison_is_its_run_at_the_live_time(
        recorded: tuple[config.RunConfig, list, Path]) -> None:
    _, records, path = recorded
    data = ReplayData(path)
    ghost = dataclasses.replace(data.view(1.0), controller="recording")
    np.testing.assert_array_equal(ghost.eta_now, records[9].eta)


@pytest.mark.parametrize(("k", "lo"), [(0, 0), (3, 0), (14, 9), (27, 20), (29, 20)])
def test_the_replay_window_is_centred_on_its_time_within_the_recording(
        recorded: tuple[config.RunConfig, list, Path], monkeypatch: pytest.MonkeyPatch,
        k: int, lo: int) -> None:
    """A window of 10 periods on a recording of 30: t in its middle, held inside the file."""
    from uuv_dash.dashboard import replay

    monkeypatch.setattr(replay, "WINDOW", 10)
    data = ReplayData(recorded[2])
    view = data.view(float(data.t[k]), around=True)
    np.testing.assert_array_equal(view.t, data.t[lo:lo + 10])
    assert view.now == k - lo and view.t[view.now] == data.t[k] and view.steps == k + 1
    np.testing.assert_array_equal(view.past().t, data.t[lo:k + 1])  # up to t, no cursor
