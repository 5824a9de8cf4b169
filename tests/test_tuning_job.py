"""The tuning job's lifecycle with a stand-in tuner: start, progress, stop, refused restart."""

from __future__ import annotations

import threading
from collections.abc import Callable

import pytest
from support import PATIENCE, poll

from uuv_dash import config
from uuv_dash.dashboard.tuning import (
    FAILED,
    FINISHED,
    IDLE,
    RUNNING,
    STOPPED,
    STOPPING,
    Trial,
    TuneRequest,
    TuningJob,
    front_indices,
)

# (rms error, peak thrust) per trial; trial 2 is infeasible, trial 3 is dominated by trial 0
VALUES = [(0.1, 0.9), (0.3, 0.5), (0.05, 0.2), (0.2, 0.95), (0.5, 0.4), (0.3, 0.5)]
FEASIBLE = [True, True, False, True, True, True]


class StepTuner:
    """A tuner whose trials finish one at a time when the test says so."""

    def __init__(self) -> None:
        self.go = threading.Semaphore(0)
        self.stop_seen = False
        self.requests: list[TuneRequest] = []

    def __call__(self, request: TuneRequest, on_trial: Callable[[Trial], None],
                 stop: threading.Event) -> None:
        self.requests.append(request)
        for i in range(request.trials):
            while not self.go.acquire(timeout=0.001):
                if stop.is_set():
                    self.stop_seen = True
                    return
            cfg = config.with_values(request.base, {"mpc.r[0]": 1.0 + i})
            on_trial(Trial(i, cfg, VALUES[i % len(VALUES)], FEASIBLE[i % len(FEASIBLE)]))


@pytest.fixture
def request_(spiral_cfg: config.RunConfig) -> TuneRequest:
    return TuneRequest(spiral_cfg, ("MPC weights",), trials=6, workers=1,
                       objectives=("rms error", "peak thrust"))


def test_front_indices(spiral_cfg: config.RunConfig) -> None:
    trials = [Trial(i, spiral_cfg, v, f) for i, (v, f) in enumerate(zip(VALUES, FEASIBLE,
                                                                        strict=True))]
    # 2 is infeasible; 3 is dominated by 0; 1 and 5 tie (neither dominates the other)
    assert front_indices(trials) == (0, 1, 4, 5)
    assert front_indices([]) == ()


def test_start_progress_and_finish(request_: TuneRequest) -> None:
    tuner = StepTuner()
    job = TuningJob(tuner)
    assert job.state().state == IDLE and job.state().progress() == "tuning: not started"
    assert job.start(request_) == ""
    st = job.state()
    assert st.state == RUNNING and st.job == 1 and st.total == 6 and st.trials == ()
    assert st.eta_s() is None and "0 / 6 trials, ETA –" in st.progress()
    for n in range(1, 4):
        tuner.go.release()
        st = poll(f"trial {n}", lambda n=n: (s := job.state()) and len(s.trials) == n and s)
    eta = st.eta_s(now=st.started + 6.0)  # 3 trials in 6 s: 3 more take 6 s
    assert eta == pytest.approx(6.0)
    assert "3 / 6 trials, ETA 6 s" in st.progress(now=st.started + 6.0)
    for _ in range(3):
        tuner.go.release()
    job.join(PATIENCE)
    st = job.state()
    assert st.state == FINISHED and len(st.trials) == 6 and st.ended >= st.started
    assert st.front == (0, 1, 4, 5)
    assert st.progress() == "tuning finished: 6 / 6 trials"
    assert [t.cfg.mpc.r[0] for t in st.trials] == [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]
    assert tuner.requests == [request_]


def test_second_start_is_refused_with_a_reason(request_: TuneRequest) -> None:
    tuner = StepTuner()
    job = TuningJob(tuner)
    assert job.start(request_) == ""
    tuner.go.release()
    poll("one trial", lambda: len(job.state().trials) == 1)
    reason = job.start(request_)
    assert reason == "a tuning job is already running (1 / 6 trials done): stop it first"
    assert job.state().job == 1 and len(tuner.requests) == 1
    job.stop()
    job.join(PATIENCE)
    # once it has ended, a new start is accepted
    assert job.start(request_) == ""
    assert job.state().job == 2 and job.state().trials == ()
    job.stop()
    job.join(PATIENCE)


def test_stop_cancels(request_: TuneRequest) -> None:
    tuner = StepTuner()
    job = TuningJob(tuner)
    assert not job.stop()  # nothing to stop
    job.start(request_)
    tuner.go.release()
    poll("one trial", lambda: len(job.state().trials) == 1)
    assert job.stop()
    assert job.state().state in (STOPPING, STOPPED)
    assert not job.stop()  # already stopping
    job.join(PATIENCE)
    st = job.state()
    assert st.state == STOPPED and tuner.stop_seen and len(st.trials) == 1
    assert st.progress() == "tuning stopped: 1 / 6 trials"


def test_a_failing_tuner_fails_the_job_and_says_why(request_: TuneRequest) -> None:
    def broken(request: TuneRequest, on_trial: Callable[[Trial], None],
               stop: threading.Event) -> None:
        raise RuntimeError("no worker could start")

    job = TuningJob(broken)
    job.start(request_)
    job.join(PATIENCE)
    st = job.state()
    assert st.state == FAILED and st.message == "RuntimeError: no worker could start"
    assert "failed" in st.progress() and "no worker could start" in st.progress()


def test_late_and_extra_reports_are_ignored(request_: TuneRequest) -> None:
    captured: list[Callable[[Trial], None]] = []

    def eager(request: TuneRequest, on_trial: Callable[[Trial], None],
              stop: threading.Event) -> None:
        captured.append(on_trial)
        for i in range(request.trials + 3):  # more than asked
            on_trial(Trial(i, request.base, (float(i), 1.0), True))

    job = TuningJob(eager)
    job.start(request_)
    job.join(PATIENCE)
    assert len(job.state().trials) == 6
    captured[0](Trial(99, request_.base, (0.0, 0.0), True))  # after the job ended
    assert len(job.state().trials) == 6


def test_request_validation(spiral_cfg: config.RunConfig) -> None:
    with pytest.raises(ValueError, match="groups"):
        TuneRequest(spiral_cfg, (), 6, 1, ("rms error",))
    with pytest.raises(ValueError, match="trials"):
        TuneRequest(spiral_cfg, ("horizons",), 0, 1, ("rms error",))
    with pytest.raises(ValueError, match="workers"):
        TuneRequest(spiral_cfg, ("horizons",), 6, 0, ("rms error",))
    with pytest.raises(ValueError, match="objectives"):
        TuneRequest(spiral_cfg, ("horizons",), 6, 1, ())
