"""Logged trajectories to follow (``reference.kind: "recorded"``): a CSV of poses, or one of
our recordings (docs/recording.md).

CSV: a header with the columns ``t, x, y, z, psi`` (s, m NED, rad) and optionally all of
``x_dot, y_dot, z_dot, psi_dot`` (earth-frame rates); other columns are ignored, so a log with
more in it reads as it is. Without the rates they are differentiated (second order). Times
must increase strictly; they are counted from the first row. A recording (``.mcap``) gives
the vehicle's pose and velocity of every control period, from its initial state at t = 0.

Every problem raises ``TrajectoryError`` naming the file, the line or column, and the cause.
"""

from __future__ import annotations

import csv
import math
import os
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

Array = np.ndarray
POSE_COLUMNS = ("t", "x", "y", "z", "psi")
RATE_COLUMNS = ("x_dot", "y_dot", "z_dot", "psi_dot")
MIN_SAMPLES = 2


class TrajectoryError(ValueError):
    """A trajectory file that cannot be followed; the message names the file and the cause."""


@dataclass(frozen=True)
class Trajectory:
    """Samples of a path: times ``t`` (n,) from 0, strictly increasing, poses ``eta`` (n, 4)
    NED with psi unwrapped, and earth-frame rates ``eta_dot`` (n, 4)."""

    t: Array
    eta: Array
    eta_dot: Array


def _float(path: str, line: int, column: str, text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise TrajectoryError(f"{path}: line {line}: {column} is not a number: "
                              f"{text.strip()!r}") from None
    if not math.isfinite(value):
        raise TrajectoryError(f"{path}: line {line}: {column} is not finite: {text.strip()}")
    return value


def _read_csv(path: str) -> tuple[Array, Array, Array | None]:
    try:
        with open(path, newline="", encoding="utf-8") as f:
            rows = list(csv.reader(f))
    except UnicodeDecodeError:
        raise TrajectoryError(f"{path}: not a text CSV file") from None
    if not rows:
        raise TrajectoryError(f"{path}: empty file (expected a header: {', '.join(POSE_COLUMNS)})")
    header = [h.strip() for h in rows[0]]
    missing = [c for c in POSE_COLUMNS if c not in header]
    if missing:
        raise TrajectoryError(f"{path}: line 1: missing column(s) {', '.join(missing)} "
                              f"(needs {', '.join(POSE_COLUMNS)})")
    rates = [c for c in RATE_COLUMNS if c in header]
    if rates and len(rates) != len(RATE_COLUMNS):
        lacking = [c for c in RATE_COLUMNS if c not in header]
        raise TrajectoryError(f"{path}: line 1: rates need all of {', '.join(RATE_COLUMNS)}; "
                              f"missing {', '.join(lacking)}")
    wanted = list(POSE_COLUMNS) + rates
    index = [header.index(c) for c in wanted]
    data = []
    for line, row in enumerate(rows[1:], start=2):
        if not row or all(not cell.strip() for cell in row):
            continue  # a blank line (a trailing newline too many)
        if len(row) != len(header):
            raise TrajectoryError(f"{path}: line {line}: {len(row)} fields, the header has "
                                  f"{len(header)}")
        data.append([_float(path, line, c, row[i]) for c, i in zip(wanted, index, strict=True)])
    if len(data) < MIN_SAMPLES:
        raise TrajectoryError(f"{path}: needs at least {MIN_SAMPLES} rows of samples, "
                              f"got {len(data)}")
    arr = np.array(data)
    return arr[:, 0], arr[:, 1:5], arr[:, 5:9] if rates else None


def _read_recording(path: str) -> tuple[Array, Array, Array]:
    from uuv_dash.recording.reader import RecordingError, read_recording

    try:
        rec = read_recording(path)
    except RecordingError as err:
        raise TrajectoryError(str(err)) from None
    a = rec.arrays
    if len(rec) < 1:
        raise TrajectoryError(f"{path}: a recording without control periods")
    if not (np.isfinite(a["eta"]).all() and np.isfinite(a["nu"]).all()):
        raise TrajectoryError(f"{path}: the recorded run diverged (non-finite pose)")
    ic = rec.config.get("initial_state", {})
    eta0 = np.array(ic.get("eta", a["eta"][0]), dtype=float)
    nu0 = np.array(ic.get("nu", a["nu"][0]), dtype=float)
    t = np.concatenate([[0.0], a["t"]])
    eta = np.vstack([eta0, a["eta"]])
    nu = np.vstack([nu0, a["nu"]])
    c, s = np.cos(eta[:, 3]), np.sin(eta[:, 3])  # eta_dot = J(psi) nu (eq. 1)
    eta_dot = nu.copy()
    eta_dot[:, 0] = c * nu[:, 0] - s * nu[:, 1]
    eta_dot[:, 1] = s * nu[:, 0] + c * nu[:, 1]
    return t, eta, eta_dot


SHIPPED = Path(__file__).resolve().parent / "data" / "presets"
"""The shipped presets' folder, where a relative path is looked up second."""


def resolve(path: str, base: str | os.PathLike[str] = SHIPPED) -> Path:
    """``path`` as given if it exists, else relative to ``base`` (the shipped presets' folder,
    so that a shipped preset names its shipped log by file name)."""
    p = Path(path).expanduser()
    if p.is_absolute() or p.exists():
        return p
    alt = Path(base) / p
    return alt if alt.exists() else p


@lru_cache(maxsize=16)
def _load(path: str, _stamp: tuple[int, int]) -> Trajectory:
    if path.lower().endswith(".mcap"):
        t, eta, eta_dot = _read_recording(path)
    else:
        t, eta, rates = _read_csv(path)
        eta_dot = rates
    steps = np.diff(t)
    if (steps <= 0).any():
        i = int(np.argmax(steps <= 0))
        raise TrajectoryError(f"{path}: time must increase strictly; sample {i + 2} has "
                              f"t = {float(t[i + 1])!r} after t = {float(t[i])!r}")
    t = t - t[0]
    eta = eta.copy()
    eta[:, 3] = np.unwrap(eta[:, 3])  # a heading logged in (-pi, pi] must not spin round
    if eta_dot is None:
        eta_dot = np.gradient(eta, t, axis=0, edge_order=2 if len(t) > 2 else 1)
    for a in (t, eta, eta_dot):
        a.setflags(write=False)
    return Trajectory(t, eta, eta_dot)


def load_trajectory(path: str | os.PathLike[str]) -> Trajectory:
    """The trajectory in ``path`` (CSV or ``.mcap``); read once per version of the file."""
    name = os.fspath(path)
    try:
        st = os.stat(name)
    except OSError as err:
        raise TrajectoryError(f"{name}: cannot be read ({err.strerror or err})") from None
    try:
        return _load(name, (st.st_mtime_ns, st.st_size))
    except OSError as err:
        raise TrajectoryError(f"{name}: cannot be read ({err.strerror or err})") from None
