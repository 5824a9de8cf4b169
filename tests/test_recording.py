"""MCAP recordings, read with the ``mcap`` package's own reader (not our writer's code): the
channels and their schemas, one state message per control period with the CSV's values, the
Foxglove types on the pose and scene channels, byte-identical files for the same run, and our
read-back equal to the run's CSV."""

from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import Writer
from support import run_cli

from uuv_dash import config
from uuv_dash.metrics import json_safe, metrics
from uuv_dash.recording import foxglove as fg
from uuv_dash.recording.reader import RecordingError, read_recording
from uuv_dash.recording.scene import layout_json, shipped_layout
from uuv_dash.recording.writer import EPOCH_NS, Recorder, record_run
from uuv_dash.records import arrays_csv, records_csv
from uuv_dash.sim import Simulation

SCHEMAS = {"/tf": "foxglove.FrameTransform", "/scene": "foxglove.SceneUpdate",
           "/uuv/state": "uuv_dash.State", "/uuv/config": "uuv_dash.Config",
           "/uuv/metrics": "uuv_dash.Metrics"}


def short(cfg: config.RunConfig, seconds: float = 4.0) -> config.RunConfig:
    return config.with_values(cfg, {"sim.duration": seconds})


@pytest.fixture(scope="module")
def spiral_recording(tmp_path_factory: pytest.TempPathFactory,
                     spiral_cfg: config.RunConfig) -> dict[str, Any]:
    cfg = short(spiral_cfg)
    records = Simulation(cfg).run()
    path = tmp_path_factory.mktemp("rec") / "run.mcap"
    m = json_safe(metrics(records, cfg))
    record_run(path, cfg, records, m)
    return {"cfg": cfg, "records": records, "path": path, "metrics": m}


def messages(path: Path) -> dict[str, list[tuple[int, dict[str, Any]]]]:
    """Per topic, (log time, decoded JSON) of every message, with mcap's reader."""
    out: dict[str, list[tuple[int, dict[str, Any]]]] = {}
    with open(path, "rb") as f:
        for _, channel, message in make_reader(f, validate_crcs=True).iter_messages():
            assert channel.message_encoding == "json"
            out.setdefault(channel.topic, []).append((message.log_time,
                                                      json.loads(message.data)))
    return out


def test_channels_and_schemas_as_an_independent_reader_sees_them(
        spiral_recording: dict[str, Any]) -> None:
    with open(spiral_recording["path"], "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    seen = {ch.topic: summary.schemas[ch.schema_id] for ch in summary.channels.values()}
    assert {t: s.name for t, s in seen.items()} == SCHEMAS
    for schema in seen.values():
        assert schema.encoding == "jsonschema"
        assert json.loads(schema.data)["title"] == schema.name
    n = len(spiral_recording["records"])
    assert n == 40  # 4 s at T = 0.1 s
    counts = {ch.topic: summary.statistics.channel_message_counts[cid]
              for cid, ch in summary.channels.items()}
    assert counts == {"/tf": n, "/scene": n + 1, "/uuv/state": n, "/uuv/config": 1,
                      "/uuv/metrics": 1}


def test_state_messages_carry_the_csv_values_at_sim_log_times(
        spiral_recording: dict[str, Any]) -> None:
    records = spiral_recording["records"]
    rows = list(csv.DictReader(io.StringIO(records_csv(records))))
    states = messages(spiral_recording["path"])["/uuv/state"]
    assert len(states) == len(rows) == len(records)
    f_max = spiral_recording["cfg"].thrusters.f_max
    for (log_time, msg), row, rec in zip(states, rows, records, strict=True):
        assert log_time == EPOCH_NS + round(rec.t * 1e9)
        assert msg["t"] == float(row["t"])
        for c in ("x", "y", "z", "psi"):
            assert msg["eta"][c] == float(row[f"eta_{c}"])
            assert msg["eta_d"][c] == float(row[f"eta_d_{c}"])
        for c in ("u", "v", "w", "r"):
            assert msg["nu"][c] == float(row[f"nu_{c}"])
            assert msg["nu_cmd"][c] == float(row[f"nu_cmd_{c}"])
            assert msg["limits"]["nu"][c] == bool(int(row[f"at_nu_limit_{c}"]))
            assert msg["limits"]["dnu"][c] == bool(int(row[f"at_dnu_limit_{c}"]))
        assert [msg["tau"][c] for c in "XYZN"] == [float(row[f"tau_{c}"]) for c in "XYZN"]
        assert len(msg["thrusters"]) == 5
        for i, th in enumerate(msg["thrusters"]):
            assert th["demanded"] == float(row[f"T{i + 1}"])
            assert th["demanded_N"] == pytest.approx(th["demanded"] * f_max, rel=1e-15)
            assert th["delivered"] == float(rec.thrust_delivered[i])
        assert abs(msg["thrust_max"]) == max(abs(th["demanded"]) for th in msg["thrusters"])
        assert msg["speed_jump"]["u"] == float(rec.dnu_cmd[0])
        assert msg["speed_jump_max"] == float(np.max(np.abs(rec.dnu_cmd)))
        assert msg["solver"]["status"] == row["status"] == "solved"
        assert msg["solver"]["time_ms"] == float(row["solve_time_ms"])
        assert set(msg) == {"t", "eta", "eta_d", "nu", "nu_d", "nu_cmd", "speed_jump",
                            "speed_jump_max", "tau", "tau_delivered", "thrusters",
                            "thrust_max", "saturated_steps", "solver", "limits", "smc"}


def test_pose_and_scene_are_foxglove_messages_in_a_z_up_world(
        spiral_recording: dict[str, Any]) -> None:
    got = messages(spiral_recording["path"])
    records = spiral_recording["records"]
    for (_, tf), rec in zip(got["/tf"], records, strict=True):
        assert (tf["parent_frame_id"], tf["child_frame_id"]) == ("world", "vehicle")
        x, y, z, psi = rec.eta
        assert [tf["translation"][k] for k in "xyz"] == [y, x, -z]  # NED -> ENU
        q = tf["rotation"]
        # The body's forward axis, rotated into world: heading psi from north, east positive.
        qv = np.array([q["x"], q["y"], q["z"]])
        fwd = np.array([1.0, 0.0, 0.0])
        fwd = fwd + 2 * np.cross(qv, np.cross(qv, fwd) + q["w"] * fwd)
        np.testing.assert_allclose(fwd, [math.sin(psi), math.cos(psi), 0.0], atol=1e-12)
        ns = tf["timestamp"]["sec"] * 10**9 + tf["timestamp"]["nsec"]
        assert ns == EPOCH_NS + round(rec.t * 1e9)
    reference, vehicle = got["/scene"][0][1]["entities"]  # at the start: the static parts
    assert reference["id"] == "reference" and len(reference["lines"][0]["points"]) > 100
    assert (vehicle["id"], vehicle["frame_id"], vehicle["frame_locked"]) == \
        ("vehicle", "vehicle", True)
    assert len(vehicle["cubes"]) == 1 and len(vehicle["arrows"]) == 5
    # each period: the prediction, in world (ENU), to the millimetre
    for (_, upd), rec in zip(got["/scene"][1:], records, strict=True):
        (pred,) = upd["entities"]
        assert (pred["id"], pred["frame_id"]) == ("prediction", "world")
        ns = pred["timestamp"]["sec"] * 10**9 + pred["timestamp"]["nsec"]
        assert ns == EPOCH_NS + round(rec.t * 1e9)
        pts = np.array([[p["x"], p["y"], p["z"]] for p in pred["lines"][0]["points"]])
        assert pts.shape == (len(rec.predicted), 3)
        np.testing.assert_allclose(pts, fg.enu(rec.predicted[:, :3]), rtol=0, atol=5e-4)
        assert np.array_equal(pts, np.round(pts, 3))
    (_, cfg_msg), = got["/uuv/config"]
    assert cfg_msg["change"] == "start"
    assert config.from_dict(config.RunConfig, cfg_msg["config"]) == spiral_recording["cfg"]
    (_, m), = got["/uuv/metrics"]
    assert m["metrics"] == spiral_recording["metrics"]


def test_read_back_equals_the_runs_csv_exactly(spiral_recording: dict[str, Any]) -> None:
    rec = read_recording(spiral_recording["path"])
    assert arrays_csv(rec.arrays) == records_csv(spiral_recording["records"])
    assert len(rec) == 40 and rec.metrics == spiral_recording["metrics"]
    records = spiral_recording["records"]
    for name in ("nu_d", "dnu_cmd", "tau_delivered", "thrust_delivered", "efficiency", "s",
                 "tau_est"):
        np.testing.assert_array_equal(rec.arrays[name], [getattr(r, name) for r in records])
    np.testing.assert_array_equal(rec.arrays["sat_steps"], [r.sat_steps for r in records])
    np.testing.assert_array_equal(rec.arrays["iterations"], [r.iterations for r in records])


@pytest.mark.parametrize("controller", ["pid", "backstepping"])
def test_round_trip_of_the_baselines(controller: str, spiral_cfg: config.RunConfig,
                                     tmp_path: Path) -> None:
    cfg = short(config.with_values(spiral_cfg, {"controller": controller}), 2.0)
    records = Simulation(cfg).run()
    record_run(tmp_path / "b.mcap", cfg, records)
    rec = read_recording(tmp_path / "b.mcap")
    assert arrays_csv(rec.arrays) == records_csv(records)
    if controller == "pid":  # no velocity command: NaN, written as null
        assert np.isnan(rec.arrays["nu_cmd"]).all()
    assert rec.metrics is None


def test_two_recordings_of_the_same_run_are_byte_identical(spiral_cfg: config.RunConfig,
                                                           tmp_path: Path) -> None:
    cfg = short(spiral_cfg, 3.0)
    blobs = []
    for i in range(2):  # two separate simulations of one config
        records = Simulation(cfg).run()
        record_run(tmp_path / f"{i}.mcap", cfg, records, json_safe(metrics(records, cfg)),
                   timings=False)
        blobs.append((tmp_path / f"{i}.mcap").read_bytes())
    assert blobs[0] == blobs[1]
    assert len(blobs[0]) > 10_000
    states = messages(tmp_path / "0.mcap")["/uuv/state"]
    assert all(m["solver"]["time_ms"] is None for _, m in states)


def test_the_cli_records_reproducibly_and_reads_back(tmp_path: Path) -> None:
    args = ["run", "spiral", "--set", "sim.duration=2", "--reproducible"]
    for name in ("a", "b"):
        code, _, err = run_cli([*args, "--record", str(tmp_path / f"{name}.mcap")])
        assert code == 0, err
    assert (tmp_path / "a.mcap").read_bytes() == (tmp_path / "b.mcap").read_bytes()
    assert not list(tmp_path.glob(".*.tmp"))  # no temporary file left beside it
    code, out, err = run_cli(["run", "spiral", "--set", "sim.duration=2", "--csv",
                              str(tmp_path / "run.csv"), "--record", str(tmp_path / "r.mcap")])
    assert code == 0, err
    code, out, err = run_cli(["read", str(tmp_path / "r.mcap"), "--csv",
                              str(tmp_path / "back.csv"), "--config", str(tmp_path / "c.json")])
    assert code == 0, err
    assert "20 control periods to t = 2.00 s, 0 live change(s), metrics at the end" in out
    assert (tmp_path / "back.csv").read_text() == (tmp_path / "run.csv").read_text()
    assert config.load(str(tmp_path / "c.json")).sim.duration == 2.0


def _foreign(path: Path) -> None:
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema("other.Thing", "jsonschema", b"{}")
        cid = w.register_channel("/other", "json", sid)
        w.add_message(cid, log_time=1, data=b"{}", publish_time=1)
        w.finish()


@pytest.mark.parametrize("kind", ["truncated", "foreign", "text", "empty"])
def test_a_bad_file_gives_exit_2_and_one_line(kind: str, spiral_recording: dict[str, Any],
                                              tmp_path: Path) -> None:
    bad = tmp_path / "bad.mcap"
    data = spiral_recording["path"].read_bytes()
    if kind == "truncated":
        bad.write_bytes(data[: len(data) * 2 // 3])
    elif kind == "foreign":
        _foreign(bad)
    elif kind == "text":
        bad.write_text("t,x,y\n1,2,3\n")
    else:
        bad.write_bytes(b"")
    with pytest.raises(RecordingError):
        read_recording(bad)
    code, out, err = run_cli(["read", str(bad)])
    assert code == 2 and out == ""
    assert len(err.strip().splitlines()) == 1 and err.startswith(f"error: {bad}: ")
    expected = "not a uuv-dash recording" if kind == "foreign" else "not a readable"
    assert expected in err


def test_live_changes_are_recorded_with_their_class(spiral_cfg: config.RunConfig,
                                                    tmp_path: Path) -> None:
    cfg = short(spiral_cfg, 2.0)
    sim = Simulation(cfg)
    classes = []
    with Recorder(tmp_path / "live.mcap", cfg) as rec:
        for k in range(20):
            if k in (5, 10):
                new = config.with_values(sim.cfg, {"mpc.np": 8} if k == 10 else
                                         {"smc.lam": [2.0, 2.0, 2.0, 2.0]})
                classes.append(sim.set_config(new).value)
                rec.config_change(sim.t, new, classes[-1])
            rec.period(sim.step())
    back = read_recording(tmp_path / "live.mcap")
    assert [(c.t, c.change) for c in back.configs] == \
        [(0.0, "start"), (0.5, classes[0]), (1.0, classes[1])]
    assert classes[0] == "hot"
    assert back.configs[2].config["mpc"]["np"] == 8
    scenes = messages(tmp_path / "live.mcap")["/scene"]
    # the reference and the vehicle at the start and at each change, then each period's
    # prediction (the new horizon's Np + 1 points after the change of Np)
    static = [t for t, m in scenes if [e["id"] for e in m["entities"]] == ["reference",
                                                                             "vehicle"]]
    assert static == [EPOCH_NS + round(c.t * 1e9) for c in back.configs]
    assert len(scenes) == 20 + 3
    (last,) = scenes[-1][1]["entities"]
    assert last["id"] == "prediction" and len(last["lines"][0]["points"]) == 9


def test_the_shipped_foxglove_layout(root: Path) -> None:
    text = shipped_layout()
    assert text == layout_json(5)
    doc = json.loads(text)
    panels = doc["configById"]
    assert panels["3D!uuv"]["followTf"] == "vehicle"
    assert [p["value"] for p in panels["Plot!thrust"]["paths"]] == \
        [f"/uuv/state.thrusters[{i}].demanded" for i in range(5)]
    assert all(p["value"].startswith("/uuv/state.speed_jump.")
               for p in panels["Plot!jump"]["paths"])
    assert len(json.loads(layout_json(8))["configById"]["Plot!thrust"]["paths"]) == 8


def test_non_finite_numbers_survive_as_strict_json(spiral_recording: dict[str, Any],
                                                   tmp_path: Path) -> None:
    """A diverged plant: NaN is null and infinity a string, and both read back."""
    import dataclasses

    records = list(spiral_recording["records"][:3])
    records[-1] = dataclasses.replace(records[-1], eta=np.array([np.inf, np.nan, -np.inf, 1.0]),
                                      thrust=np.full(5, np.nan), status="diverged")
    record_run(tmp_path / "d.mcap", spiral_recording["cfg"], records)
    got = messages(tmp_path / "d.mcap")  # json.loads in strict mode would choke on NaN
    last = got["/uuv/state"][-1][1]
    assert last["eta"] == {"x": "inf", "y": None, "z": "-inf", "psi": 1.0}
    assert got["/tf"][-1][1]["translation"]["x"] is None
    assert arrays_csv(read_recording(tmp_path / "d.mcap").arrays) == records_csv(records)


def test_a_run_is_recorded_from_its_arrays_as_from_its_records(spiral_cfg: config.RunConfig,
                                                               tmp_path: Path) -> None:
    """``record_run`` reads a run's ``Records`` whole (its columns and plans); a list of the
    same records, read one by one, gives the very same file."""
    cfg = config.with_values(spiral_cfg, {"sim.duration": 60.0})  # 600 periods: two chunks
    records = Simulation(cfg).run()
    assert hasattr(records, "column")
    record_run(tmp_path / "arrays.mcap", cfg, records, timings=False)
    record_run(tmp_path / "list.mcap", cfg, list(records), timings=False)
    data = (tmp_path / "arrays.mcap").read_bytes()
    assert data == (tmp_path / "list.mcap").read_bytes()
    assert len(messages(tmp_path / "arrays.mcap")["/uuv/state"]) == 600
