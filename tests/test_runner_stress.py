"""Live changes under load: the dashboard's simulation thread hammered from several threads.

The runner plays at maximum speed while worker threads fire thousands of random actions at it
- valid and invalid config proposals (weights, gains, limits, horizons, cold changes such as the
controller or the control period), pause/play/step/reset, speed changes, comparison runs and
preset switches - and a monitor thread keeps checking what a viewer would see. Promises:

* the running config is always valid: every published snapshot's config re-validates from its
  JSON form, and so does every config the runner hands out;
* the loop never dies: the thread stays alive and simulated time keeps advancing;
* every proposal is either accepted (returned) or rejected with a ConfigError naming the field,
  nothing else is raised, and an accepted change is applied: with one thread per field, each
  field ends at its thread's last value and never goes backwards in between.
"""

from __future__ import annotations

import contextlib
import queue
import random
import sys
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from support import PATIENCE, poll

from uuv_dash import config as conf
from uuv_dash.config import CONTROLLER_NAMES, ConfigError, RunConfig, get_path
from uuv_dash.dashboard.runner import SPEEDS, SimRunner, Snapshot
from uuv_dash.presets import load_preset, preset_names

ROOT = Path(__file__).resolve().parents[1]
PRESETS = ROOT / "presets"
PRESET_NAMES = preset_names(PRESETS)
START = load_preset("spiral", PRESETS)


def revalidates(cfg: RunConfig) -> bool:
    """The config survives a full JSON round trip through the validating loader."""
    return conf.loads(conf.dumps(cfg)) == cfg


@pytest.fixture
def runner() -> Iterator[SimRunner]:
    r = SimRunner(START, preset="spiral", speed=None, playing=True)
    r.start()
    yield r
    if r.alive:
        r.stop(PATIENCE)


# ---------------------------------------------------------------------------------------------
# Random actions
# ---------------------------------------------------------------------------------------------


def _log(rng: random.Random, lo: float, hi: float) -> float:
    return 10 ** rng.uniform(lo, hi)


VALID: dict[str, Callable[[random.Random], Any]] = {
    "mpc.np": lambda r: r.randint(1, 60),
    "mpc.nc": lambda r: r.randint(1, 30),  # rejected whenever > np
    "mpc.sample_time": lambda r: r.choice([0.05, 0.1, 0.15, 0.2]),  # rebuild; may not divide
    "sim.inner_dt": lambda r: r.choice([0.01, 0.02, 0.025, 0.05]),  # rebuild; may not divide
    "controller": lambda r: r.choice(CONTROLLER_NAMES),  # restart
    "sim.duration": lambda r: r.uniform(2.0, 60.0),
    "thrusters.saturate": lambda r: r.random() < 0.8,
    "disturbance.mass_mismatch": lambda r: r.uniform(-0.5, 0.5),
    "disturbance.damping_mismatch": lambda r: r.uniform(-0.5, 0.5),
    **{f"mpc.q[{i}]": (lambda r: _log(r, -3, 6)) for i in range(4)},
    **{f"mpc.r[{i}]": (lambda r: _log(r, -6, 4)) for i in range(4)},
    **{f"smc.k[{i}]": (lambda r: _log(r, 0, 3)) for i in range(4)},
    **{f"smc.lam[{i}]": (lambda r: _log(r, -1, 1)) for i in range(4)},
    **{f"smc.gamma[{i}]": (lambda r: _log(r, 0, 2)) for i in range(4)},
    **{f"limits.nu_max[{i}]": (lambda r: r.uniform(-0.5, 4.0)) for i in range(4)},  # may cross
    **{f"limits.nu_min[{i}]": (lambda r: r.uniform(-4.0, 0.5)) for i in range(4)},
    **{f"limits.dnu_max[{i}]": (lambda r: r.uniform(-0.05, 1.0)) for i in range(4)},
    **{f"limits.dnu_min[{i}]": (lambda r: r.uniform(-1.0, 0.05)) for i in range(4)},
    **{f"disturbance.current[{i}]": (lambda r: r.uniform(-1.0, 1.0)) for i in range(3)},
}
# Always invalid, and the field the error must name.
INVALID: list[tuple[dict[str, Any], str]] = [
    ({"mpc.np": 0}, "mpc.np"), ({"mpc.nc": 101}, "mpc.nc"), ({"mpc.q[0]": "ten"}, "mpc.q[0]"),
    ({"mpc.r[2]": float("nan")}, "mpc.r[2]"), ({"mpc.q[1]": -1.0}, "mpc.q[1]"),
    ({"smc.k[3]": float("inf")}, "smc.k[3]"), ({"limits.nu_max[0]": 1e9}, "limits.nu_max[0]"),
    ({"limits.dnu_min[1]": 0.5}, "limits.dnu_min[1]"), ({"mpc.q[9]": 1.0}, "mpc.q[9]"),
    ({"nosuch.field": 1}, "nosuch"), ({"mpc.horizon": 3}, "mpc.horizon"),
    ({"controller": "lqr"}, "controller"), ({"thrusters.saturate": "yes"}, "thrusters.saturate"),
    ({"sim.duration": 0.0}, "sim.duration"), ({"mpc.np": 2.5}, "mpc.np"),
]


@dataclass
class Tally:
    """What happened to each action; every action lands in exactly one outcome."""

    attempted: int = 0
    outcomes: Counter[str] = field(default_factory=Counter)
    unexpected: list[str] = field(default_factory=list)
    lock: threading.Lock = field(default_factory=threading.Lock)

    def add(self, outcome: str, problem: str = "") -> None:
        with self.lock:
            self.outcomes[outcome] += 1
            if problem:
                self.unexpected.append(problem)


def chaos_worker(runner: SimRunner, seed: int, n: int, tally: Tally, pace: float,
                 until: Callable[[], bool] = lambda: True, cap: int | None = None) -> None:
    """``n`` random actions, each after a random pause of up to ``pace`` seconds; then more
    until ``until()`` holds, at most ``cap`` in all (a hang guard: the caller checks)."""
    rng = random.Random(seed)
    fields = list(VALID)
    done = 0
    while done < n or (not until() and done < (cap or n)):
        done += 1
        time.sleep(rng.uniform(0.0, pace))
        with tally.lock:
            tally.attempted += 1
        roll = rng.random()
        try:
            if roll < 0.45:  # one or two fields, as a widget or a min/max pair sends them
                keys = rng.sample(fields, rng.choice([1, 1, 1, 2]))
                try:
                    new = runner.propose({k: VALID[k](rng) for k in keys})
                except ConfigError as err:  # e.g. Nc > Np, crossed limits, T / inner_dt
                    tally.add("proposal rejected", "" if err.path and err.message
                              else f"no field named: {err}")
                else:
                    tally.add("proposal accepted", "" if revalidates(new) else "invalid config")
            elif roll < 0.60:
                values, path = rng.choice(INVALID)
                try:
                    runner.propose(values)
                except ConfigError as err:
                    ok = err.message and (err.path == path or err.path.startswith(path))
                    tally.add("proposal rejected", "" if ok else f"{values}: {err.path!r}")
                else:
                    tally.add("invalid accepted", f"{values} was accepted")
            elif roll < 0.90:
                cmd = rng.choice(["play", "play", "pause", "step", "reset", "speed"])
                if cmd == "step":
                    runner.step(rng.randint(1, 3))
                elif cmd == "speed":
                    runner.set_speed(rng.choice([*SPEEDS, None, None, None]))
                else:
                    getattr(runner, cmd)()
                tally.add("command queued")
            elif roll < 0.95:
                name = rng.choice(PRESET_NAMES)
                runner.load_config(load_preset(name, PRESETS), preset=name)
                tally.add("preset switch queued")
            elif roll < 0.97:
                runner.set_comparison(rng.choice([None, None, *CONTROLLER_NAMES]))
                tally.add("command queued")
            else:  # refused before anything is queued
                try:
                    if rng.random() < 0.5:
                        runner.set_speed(rng.choice([3.0, -1.0, 0.0, 1e9]))
                    else:
                        runner.set_comparison("lqr")
                except ValueError:
                    tally.add("command refused")
                else:
                    tally.add("invalid accepted", "a bad speed/comparison was accepted")
        except Exception as err:  # the promise under test: nothing else comes out
            tally.add("unexpected exception", f"{type(err).__name__}: {err}")


@dataclass
class Watch:
    """The monitor's findings."""

    samples: int = 0
    problems: list[str] = field(default_factory=list)
    t_changes: int = 0
    versions: set[int] = field(default_factory=set)
    max_t: float = 0.0
    sim_time: float = 0.0
    """Simulated seconds seen (sum of forward moves of t, across resets)."""


def monitor(runner: SimRunner, stop: threading.Event, watch: Watch) -> None:
    last: Snapshot | None = None
    checked: set[int] = set()
    while not stop.is_set():
        snap = runner.snapshot()
        watch.samples += 1
        if not runner.alive:
            watch.problems.append("the simulation thread died")
            return
        if id(snap.cfg) not in checked:  # validating is slow: once per config object
            if not revalidates(snap.cfg):
                watch.problems.append(f"snapshot {snap.seq} holds an invalid config")
            latest = runner.latest_config()
            if not revalidates(latest):
                watch.problems.append("latest_config() is invalid")
            checked.add(id(snap.cfg))
        if last is not None:
            if snap.seq < last.seq or snap.cfg_version < last.cfg_version:
                watch.problems.append(f"went backwards: seq {last.seq}->{snap.seq}")
            if snap.t != last.t:
                watch.t_changes += 1
                if snap.run_id == last.run_id and snap.t > last.t:
                    watch.sim_time += snap.t - last.t
        if not np.isfinite(snap.t) or snap.t < 0:
            watch.problems.append(f"bad sim time {snap.t}")
        watch.versions.add(snap.cfg_version)
        watch.max_t = max(watch.max_t, snap.t)
        last = snap
        time.sleep(0.002)


THREADS, ACTIONS, PACE = 6, 450, 0.03  # 2700 actions, offered at up to ~300 per second
TIME_CHANGES, VERSIONS = 50, 100
"""What the storm waits for the loop to show while it goes on: a quiet run sees several
hundred of each within its first 2 700 actions."""
CAP = 20 * ACTIONS
"""The hang guard: a loop the storm froze makes no time change however long the storm lasts."""


def test_thousands_of_random_actions_from_many_threads(runner: SimRunner) -> None:
    tally, watch, stop = Tally(), Watch(), threading.Event()
    mon = threading.Thread(target=monitor, args=(runner, stop, watch))
    mon.start()

    def enough() -> bool:
        return watch.t_changes >= TIME_CHANGES and len(watch.versions) >= VERSIONS

    workers = [threading.Thread(target=chaos_worker,
                                args=(runner, 1000 + i, ACTIONS, tally, PACE, enough, CAP))
               for i in range(THREADS)]
    start = time.monotonic()
    for w in workers:
        w.start()
    for w in workers:
        w.join(30 * PATIENCE)
    elapsed = time.monotonic() - start
    assert not any(w.is_alive() for w in workers), "a worker hung"
    during = (watch.t_changes, watch.sim_time, watch.samples, len(watch.versions))
    # The loop still runs: back to a known state, then time must advance.
    runner.load_config(START, preset="spiral")
    runner.set_comparison(None)
    runner.set_speed(None)
    runner.play()
    poll("the config to settle", lambda: runner.snapshot().cfg == START)
    t0 = runner.snapshot().t
    poll("time to advance after the storm", lambda: runner.snapshot().t > t0 + 1.0)
    stop.set()
    mon.join(PATIENCE)

    o = tally.outcomes
    print(f"\nstress: {tally.attempted} actions in {elapsed:.1f} s from {THREADS} threads; "
          f"{dict(o)}; {during[2]} snapshots checked during the storm, {len(watch.versions)} "
          f"config versions, {during[0]} time changes, {during[1]:.0f} s simulated")
    assert tally.unexpected == []
    assert watch.problems == []
    assert sum(o.values()) == tally.attempted >= THREADS * ACTIONS
    assert o["proposal accepted"] > 800 and o["proposal rejected"] > 300
    assert o["command queued"] > 600 and o["preset switch queued"] > 50
    assert o["command refused"] > 20
    assert runner.alive
    # Time advanced and configs changed *during* the storm, not only after it: the storm went
    # on until the loop had shown both, whatever the machine's speed, and only a loop the
    # storm froze reaches the hang guard (CAP actions per thread).
    assert during[0] >= TIME_CHANGES and during[3] >= VERSIONS, (
        f"after {tally.attempted} actions the loop had made {during[0]} time changes and "
        f"{during[3]} config versions")


OFFSET = 1000.0
"""Owned fields count up from here: above every preset's value, so any decrease is a revert."""


def owner(runner: SimRunner, path: str, n: int, last: dict[str, float],
          errors: list[str]) -> None:
    for i in range(1, n + 1):
        try:
            runner.propose({path: OFFSET + i})
            last[path] = OFFSET + i
        except Exception as err:
            errors.append(f"{path}: {type(err).__name__}: {err}")
        time.sleep(0.002)


def commander(runner: SimRunner, stop: threading.Event, seed: int) -> None:
    rng = random.Random(seed)
    while not stop.is_set():
        rng.choice([runner.play, runner.play, runner.pause, runner.reset,
                    lambda: runner.step(2)])()
        time.sleep(rng.uniform(0.0, 0.02))


OWNED = ["mpc.q[0]", "mpc.q[1]", "mpc.r[3]", "smc.k[0]", "smc.gamma[2]", "pid.kp[1]"]


class DelayAfterRelease:
    """A stand-in for the runner's lock that pauses the simulation thread right after it leaves
    the critical section of ``_apply_pending``: fault injection of the scheduler, widening a
    window that is otherwise a few bytecodes wide. Either ``pause`` s every time, or once with a
    ``handshake``: set ``in_window``, then wait for ``proceed``."""

    def __init__(self, lock: Any, pause: float = 0.0, handshake: bool = False) -> None:
        self._lock = lock
        self.pause, self.handshake = pause, handshake
        self.in_window = threading.Event()
        self.proceed = threading.Event()

    def __enter__(self) -> Any:
        return self._lock.__enter__()

    def __exit__(self, *exc: Any) -> Any:
        out = self._lock.__exit__(*exc)
        caller = sys._getframe(1)
        if (threading.current_thread().name == "uuv-sim"
                and caller.f_code.co_name == "_apply_pending"
                and caller.f_locals.get("new") is not None):
            if self.handshake:
                self.handshake = False
                self.in_window.set()
                self.proceed.wait(PATIENCE)
            elif self.pause:
                time.sleep(self.pause)
        return out


def test_every_accepted_change_is_applied_and_none_is_lost() -> None:
    """One thread per field, counting up, while commands keep the loop busy. A change that was
    accepted and then lost (overwritten by a proposal built on a stale config) shows as a field
    going backwards in a snapshot. The scheduler is made slow right after the runner's critical
    section (1 ms), as a loaded machine can make it; a correct runner does not care.

    Regression: ``_apply_pending`` used to assign ``_running`` after releasing the lock, and a
    proposal made in that window reverted the change just taken."""
    r = SimRunner(START, preset="spiral", speed=None, playing=True)
    r._lock = DelayAfterRelease(r._lock, pause=0.001)  # type: ignore[assignment]
    r.start()
    stop, errors, last = threading.Event(), [], {}
    backwards: set[str] = set()
    seen = dict.fromkeys(OWNED, 0.0)

    def watch() -> None:
        while not stop.is_set():
            cfg = r.snapshot().cfg
            for p in OWNED:
                v = get_path(cfg, p)
                if v < seen[p]:
                    backwards.add(p)
                seen[p] = max(seen[p], v)
            time.sleep(0.0005)

    try:
        watcher = threading.Thread(target=watch)
        cmds = [threading.Thread(target=commander, args=(r, stop, s)) for s in (1, 2)]
        owners = [threading.Thread(target=owner, args=(r, p, 150, last, errors)) for p in OWNED]
        for t in (watcher, *cmds, *owners):
            t.start()
        for t in owners:
            t.join(10 * PATIENCE)
        r.play()
        final = poll("the pending change to land",
                     lambda: (s := r.snapshot()).cfg is r.latest_config() and s.cfg)
        stop.set()
        for t in (watcher, *cmds):
            t.join(PATIENCE)
        assert errors == []
        assert last == dict.fromkeys(OWNED, OFFSET + 150)
        assert r.alive and revalidates(final)
        assert backwards == set(), f"accepted changes were lost: {sorted(backwards)}"
        assert {p: get_path(final, p) for p in OWNED} == last
    finally:
        stop.set()
        r.stop(PATIENCE)


def test_a_proposal_racing_the_apply_is_not_lost() -> None:
    """The same race, step by step: the simulation thread takes change A and is held right
    after the lock; change B is proposed; then the thread goes on. Both must end up running."""
    r = SimRunner(START, preset="spiral", playing=False)
    gate = DelayAfterRelease(r._lock, handshake=True)
    r._lock = gate  # type: ignore[assignment]
    r.start()
    try:
        r.propose({"mpc.q[0]": 111.0})  # taken by the sim thread, which then stalls
        assert gate.in_window.wait(PATIENCE)
        r.propose({"smc.k[0]": 222.0})  # a second widget commits at that moment
        gate.proceed.set()
        final = poll("both changes to land", lambda: (c := r.latest_config()).smc.k[0] == 222.0
                     and r.snapshot().cfg is c and c)
    finally:
        gate.proceed.set()
        r.stop(PATIENCE)
    assert final.mpc.q[0] == 111.0, "the first change was lost"


def test_a_burst_of_commands_does_not_freeze_the_loop() -> None:
    """Regression: ``_drain`` applied commands until the queue was empty, so while they came
    faster than they were applied the loop never published and stop() timed out.

    Judged by order, not by the clock: snapshots must be published, and stop() must return,
    while most of the backlog is still queued. A slower machine only makes the backlog last
    longer (the drain's budget is wall time), so this holds at any speed."""
    r = SimRunner(conf.with_values(START, {"sim.duration": 1e5}), speed=None, playing=False)
    r.start()
    stopped = False
    try:
        seq0 = r.snapshot().seq
        for _ in range(5000):  # a script (or a stuck key) sending Step as fast as it can
            r.step(1)
        poll("5 snapshots during the backlog", lambda: r.snapshot().seq - seq0 >= 5)
        backlog_at_publish = r._commands.qsize()
        t_seen = r.snapshot().t
        r.stop(PATIENCE)
        stopped = True
        backlog_at_stop = r._commands.qsize()
    finally:
        if not stopped:
            with contextlib.suppress(queue.Empty):  # drop the backlog, then let it stop
                while True:
                    r._commands.get_nowait()
            r.stop(PATIENCE)
    assert t_seen > 0.0
    assert backlog_at_publish > 2500, "snapshots only came once the backlog was worked off"
    assert backlog_at_stop > 0, "stop() waited for the whole backlog"


def test_a_huge_step_count_is_refused_or_stays_responsive() -> None:
    r = SimRunner(conf.with_values(START, {"sim.duration": 1e5}), speed=None, playing=False)
    r.start()
    stopped = False
    try:
        try:
            r.step(10**6)
        except ValueError as err:
            assert "1.." in str(err)
            return  # refused up front, with the allowed range: as good
        seq0 = r.snapshot().seq
        poll("snapshots while stepping", lambda: r.snapshot().seq - seq0 >= 3)
        r.stop(PATIENCE)
        stopped = True
        assert r.snapshot().main.steps < 10**6, "stop() waited for the whole step command"
    finally:
        if not stopped:
            r._halted = "test cleanup"  # the step loop checks it every step
            r.stop(PATIENCE)
